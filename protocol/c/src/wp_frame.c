/*
 * Message layouts (SPEC.md section 8) and framing (sections 2, 5, 6, 13).
 *
 * Every multi-octet field is written and read octet by octet, little-endian,
 * with explicit shifts and masks; values are widened to uint_least32_t before
 * any shift by 16 or 24 (int is 16 bits on the C28x).
 */
#include "wiprig_proto.h"

/* ------------------------------------------------------------------------- */
/* Field helpers. `o` is an octet offset within the buffer.                  */
/* ------------------------------------------------------------------------- */

static void put_u8(wp_octet *p, size_t o, unsigned int v)
{
    p[o] = (wp_octet)(v & 0xFFu);
}

static void put_u16(wp_octet *p, size_t o, uint_least16_t v)
{
    p[o] = (wp_octet)(v & 0xFFu);
    p[o + 1u] = (wp_octet)((v >> 8) & 0xFFu);
}

static void put_u32(wp_octet *p, size_t o, uint_least32_t v)
{
    p[o] = (wp_octet)(v & 0xFFu);
    p[o + 1u] = (wp_octet)((v >> 8) & 0xFFu);
    p[o + 2u] = (wp_octet)((v >> 16) & 0xFFu);
    p[o + 3u] = (wp_octet)((v >> 24) & 0xFFu);
}

/* Signed -> unsigned conversion is defined by C as the value modulo 2^N, so
 * the low 16 / 32 bits are the two's complement pattern whatever the width of
 * the unsigned type. No implementation-defined behaviour. */
static void put_i16(wp_octet *p, size_t o, int_least16_t v)
{
    put_u16(p, o, (uint_least16_t)v);
}

static void put_i32(wp_octet *p, size_t o, int_least32_t v)
{
    put_u32(p, o, (uint_least32_t)v);
}

static void put_zeros(wp_octet *p, size_t o, size_t n)
{
    size_t i;
    for (i = 0; i < n; i++) {
        p[o + i] = 0;
    }
}

static uint_least8_t get_u8(const wp_octet *p, size_t o)
{
    return (uint_least8_t)(p[o] & 0xFFu);
}

static uint_least16_t get_u16(const wp_octet *p, size_t o)
{
    return (uint_least16_t)((p[o] & 0xFFu) | ((p[o + 1u] & 0xFFu) << 8));
}

static uint_least32_t get_u32(const wp_octet *p, size_t o)
{
    return (uint_least32_t)(p[o] & 0xFFu) | ((uint_least32_t)(p[o + 1u] & 0xFFu) << 8) |
           ((uint_least32_t)(p[o + 2u] & 0xFFu) << 16) | ((uint_least32_t)(p[o + 3u] & 0xFFu) << 24);
}

/* Unsigned -> signed without implementation-defined conversions: values with
 * the sign bit set are computed as (u - 2^15) - 2^15, every step in range.
 * Assumes int_least16_t can hold -32768 (two's complement; true on the C28x
 * and on every host; the TI compiler's plain cast would give the same). */
static int_least16_t get_i16(const wp_octet *p, size_t o)
{
    uint_least16_t u = get_u16(p, o);
    if (u & 0x8000u) {
        return (int_least16_t)((int_least16_t)(u - 0x8000u) - 0x7FFF - 1);
    }
    return (int_least16_t)u;
}

/* As get_i16; assumes int_least32_t can hold -2^31. */
static int_least32_t get_i32(const wp_octet *p, size_t o)
{
    uint_least32_t u = get_u32(p, o);
    if (u & UINT32_C(0x80000000)) {
        return (int_least32_t)(u - UINT32_C(0x80000000)) - INT32_C(0x7FFFFFFF) - 1;
    }
    return (int_least32_t)u;
}

/* ------------------------------------------------------------------------- */
/* Message type information                                                  */
/* ------------------------------------------------------------------------- */

size_t wp_payload_len(unsigned int msg_type)
{
    switch (msg_type) {
    case WP_MSG_HELLO: return WP_HELLO_PAYLOAD_LEN;
    case WP_MSG_CONFIGURE: return WP_CONFIGURE_PAYLOAD_LEN;
    case WP_MSG_COMMAND: return WP_COMMAND_PAYLOAD_LEN;
    case WP_MSG_SENSOR_FRAME: return WP_SENSOR_FRAME_PAYLOAD_LEN;
    case WP_MSG_RIG_HEARTBEAT: return WP_RIG_HEARTBEAT_PAYLOAD_LEN;
    case WP_MSG_HELLO_ACK: return WP_HELLO_ACK_PAYLOAD_LEN;
    case WP_MSG_CONFIGURE_ACK: return WP_CONFIGURE_ACK_PAYLOAD_LEN;
    case WP_MSG_CONFIGURE_REFUSED: return WP_CONFIGURE_REFUSED_PAYLOAD_LEN;
    case WP_MSG_ACTUATOR_FRAME: return WP_ACTUATOR_FRAME_PAYLOAD_LEN;
    case WP_MSG_FAULT: return WP_FAULT_PAYLOAD_LEN;
    case WP_MSG_DUT_HEARTBEAT: return WP_DUT_HEARTBEAT_PAYLOAD_LEN;
    default: return 0;
    }
}

size_t wp_wire_len_for_payload(size_t payload_len)
{
    return wp_cobs_max_encoded_len(WP_HEADER_LEN + payload_len + WP_CRC_LEN);
}

size_t wp_wire_len(unsigned int msg_type)
{
    size_t n = wp_payload_len(msg_type);
    return n == 0u ? 0u : wp_wire_len_for_payload(n);
}

int wp_is_frozen(unsigned int msg_type)
{
    return msg_type == WP_MSG_HELLO || msg_type == WP_MSG_HELLO_ACK;
}

const char *wp_msg_type_name(unsigned int msg_type)
{
    switch (msg_type) {
    case WP_MSG_HELLO: return "Hello";
    case WP_MSG_CONFIGURE: return "Configure";
    case WP_MSG_COMMAND: return "Command";
    case WP_MSG_SENSOR_FRAME: return "SensorFrame";
    case WP_MSG_RIG_HEARTBEAT: return "RigHeartbeat";
    case WP_MSG_HELLO_ACK: return "HelloAck";
    case WP_MSG_CONFIGURE_ACK: return "ConfigureAck";
    case WP_MSG_CONFIGURE_REFUSED: return "ConfigureRefused";
    case WP_MSG_ACTUATOR_FRAME: return "ActuatorFrame";
    case WP_MSG_FAULT: return "Fault";
    case WP_MSG_DUT_HEARTBEAT: return "DutHeartbeat";
    default: return NULL;
    }
}

const char *wp_result_name(int result)
{
    switch (result) {
    case WP_OK: return "ok";
    case WP_PENDING: return "pending";
    case WP_ERR_OVERSIZE: return "oversize";
    case WP_ERR_COBS: return "cobs";
    case WP_ERR_RUNT: return "runt";
    case WP_ERR_CRC: return "crc";
    case WP_ERR_VERSION_MISMATCH: return "version_mismatch";
    case WP_ERR_UNKNOWN_TYPE: return "unknown_type";
    case WP_ERR_BAD_LENGTH: return "bad_length";
    default: return "?";
    }
}

/* ------------------------------------------------------------------------- */
/* Payloads, one function pair per table of SPEC.md section 8                */
/* ------------------------------------------------------------------------- */

/* 8.1 Hello (frozen) */
void wp_pack_hello(const wp_hello *m, wp_octet *p)
{
    put_u8(p, 0, m->protocol_version);
    put_u8(p, 1, 0); /* reserved */
    put_u32(p, 2, m->sample_rate_hz);
    put_u32(p, 6, m->encoder_counts_per_rev);
    put_u32(p, 10, m->gyro_nrad_s_per_lsb);
    put_u32(p, 14, m->accel_nm_s2_per_lsb);
}

void wp_unpack_hello(const wp_octet *p, wp_hello *m)
{
    m->protocol_version = get_u8(p, 0);
    m->sample_rate_hz = get_u32(p, 2);
    m->encoder_counts_per_rev = get_u32(p, 6);
    m->gyro_nrad_s_per_lsb = get_u32(p, 10);
    m->accel_nm_s2_per_lsb = get_u32(p, 14);
}

/* 8.2 Configure: unmasked values and reserved mask bits are sent as 0 and ignored on receipt. */
void wp_pack_configure(const wp_configure *m, wp_octet *p)
{
    unsigned int mask = m->field_mask & WP_CFG_KNOWN;
    put_u16(p, 0, (uint_least16_t)mask);
    put_u8(p, 2, ((mask & WP_CFG_HFMC_ENABLED) && m->hfmc_enabled) ? 1u : 0u);
    put_u8(p, 3, (mask & WP_CFG_OBSERVER) ? m->observer : 0u);
    put_i32(p, 4, (mask & WP_CFG_H_GAIN) ? m->h_gain_urad_per_ns : 0);
    if (mask & WP_CFG_DEAD_ZONE) {
        put_u32(p, 8, m->dead_zone_lower_mn);
        put_u32(p, 12, m->dead_zone_upper_mn);
    } else {
        put_zeros(p, 8, 8);
    }
    put_i32(p, 16, (mask & WP_CFG_OBSERVER_POLE) ? m->observer_pole_mrad_s : 0);
}

void wp_unpack_configure(const wp_octet *p, wp_configure *m)
{
    unsigned int mask = get_u16(p, 0) & WP_CFG_KNOWN;
    m->field_mask = (uint_least16_t)mask;
    m->hfmc_enabled = (uint_least8_t)(((mask & WP_CFG_HFMC_ENABLED) && get_u8(p, 2) != 0u) ? 1u : 0u);
    m->observer = (mask & WP_CFG_OBSERVER) ? get_u8(p, 3) : 0u;
    m->h_gain_urad_per_ns = (mask & WP_CFG_H_GAIN) ? get_i32(p, 4) : 0;
    m->dead_zone_lower_mn = (mask & WP_CFG_DEAD_ZONE) ? get_u32(p, 8) : 0u;
    m->dead_zone_upper_mn = (mask & WP_CFG_DEAD_ZONE) ? get_u32(p, 12) : 0u;
    m->observer_pole_mrad_s = (mask & WP_CFG_OBSERVER_POLE) ? get_i32(p, 16) : 0;
}

/* 8.3 Command */
void wp_pack_command(const wp_command *m, wp_octet *p)
{
    put_u8(p, 0, m->kind);
    put_u8(p, 1, 0); /* reserved */
    put_u16(p, 2, m->watchdog_ms);
}

void wp_unpack_command(const wp_octet *p, wp_command *m)
{
    m->kind = get_u8(p, 0);
    m->watchdog_ms = get_u16(p, 2);
}

/* 8.4 SensorFrame */
void wp_pack_sensor_frame(const wp_sensor_frame *m, wp_octet *p)
{
    put_i32(p, 0, m->encoder_left);
    put_i32(p, 4, m->encoder_right);
    put_i16(p, 8, m->gyro);
    put_i16(p, 10, m->accel_x);
    put_i16(p, 12, m->accel_z);
    put_u32(p, 14, m->rig_tick_us);
}

void wp_unpack_sensor_frame(const wp_octet *p, wp_sensor_frame *m)
{
    m->encoder_left = get_i32(p, 0);
    m->encoder_right = get_i32(p, 4);
    m->gyro = get_i16(p, 8);
    m->accel_x = get_i16(p, 10);
    m->accel_z = get_i16(p, 12);
    m->rig_tick_us = get_u32(p, 14);
}

/* 8.5 RigHeartbeat */
void wp_pack_rig_heartbeat(const wp_rig_heartbeat *m, wp_octet *p)
{
    put_u32(p, 0, m->uptime_ms);
}

void wp_unpack_rig_heartbeat(const wp_octet *p, wp_rig_heartbeat *m)
{
    m->uptime_ms = get_u32(p, 0);
}

/* 8.6 HelloAck (frozen) */
void wp_pack_hello_ack(const wp_hello_ack *m, wp_octet *p)
{
    size_t i;
    put_u8(p, 0, m->protocol_version);
    put_u8(p, 1, m->status);
    for (i = 0; i < WP_FIRMWARE_NAME_LEN; i++) {
        put_u8(p, 2u + i, m->firmware_name[i]);
    }
    put_u8(p, 18, m->firmware_major);
    put_u8(p, 19, m->firmware_minor);
    put_u16(p, 20, m->firmware_patch);
    put_u32(p, 22, m->capabilities);
}

void wp_unpack_hello_ack(const wp_octet *p, wp_hello_ack *m)
{
    size_t i;
    m->protocol_version = get_u8(p, 0);
    m->status = get_u8(p, 1);
    for (i = 0; i < WP_FIRMWARE_NAME_LEN; i++) {
        m->firmware_name[i] = (wp_octet)(p[2u + i] & 0xFFu);
    }
    m->firmware_major = get_u8(p, 18);
    m->firmware_minor = get_u8(p, 19);
    m->firmware_patch = get_u16(p, 20);
    m->capabilities = get_u32(p, 22);
}

/* 8.7 ConfigureAck */
void wp_pack_configure_ack(const wp_configure_ack *m, wp_octet *p)
{
    put_u16(p, 0, m->applied_mask);
}

void wp_unpack_configure_ack(const wp_octet *p, wp_configure_ack *m)
{
    m->applied_mask = get_u16(p, 0);
}

/* 8.8 ConfigureRefused */
void wp_pack_configure_refused(const wp_configure_refused *m, wp_octet *p)
{
    put_u8(p, 0, m->reason);
    put_u8(p, 1, m->field);
}

void wp_unpack_configure_refused(const wp_octet *p, wp_configure_refused *m)
{
    m->reason = get_u8(p, 0);
    m->field = get_u8(p, 1);
}

/* 8.9 ActuatorFrame */
void wp_pack_actuator_frame(const wp_actuator_frame *m, wp_octet *p)
{
    put_i16(p, 0, m->motor_left_mv);
    put_i16(p, 2, m->motor_right_mv);
    put_i32(p, 4, m->fd_hat_mn);
    put_i32(p, 8, m->theta_hat_urad);
    put_i32(p, 12, m->phi_ref_urad);
    put_u16(p, 16, m->status);
}

void wp_unpack_actuator_frame(const wp_octet *p, wp_actuator_frame *m)
{
    m->motor_left_mv = get_i16(p, 0);
    m->motor_right_mv = get_i16(p, 2);
    m->fd_hat_mn = get_i32(p, 4);
    m->theta_hat_urad = get_i32(p, 8);
    m->phi_ref_urad = get_i32(p, 12);
    m->status = get_u16(p, 16);
}

/* 8.10 Fault */
void wp_pack_fault(const wp_fault *m, wp_octet *p)
{
    put_u8(p, 0, m->code);
    put_u8(p, 1, 0); /* reserved */
    put_u32(p, 2, m->detail);
}

void wp_unpack_fault(const wp_octet *p, wp_fault *m)
{
    m->code = get_u8(p, 0);
    m->detail = get_u32(p, 2);
}

/* 8.11 DutHeartbeat */
void wp_pack_dut_heartbeat(const wp_dut_heartbeat *m, wp_octet *p)
{
    put_u32(p, 0, m->uptime_ms);
    put_u16(p, 4, m->status);
}

void wp_unpack_dut_heartbeat(const wp_octet *p, wp_dut_heartbeat *m)
{
    m->uptime_ms = get_u32(p, 0);
    m->status = get_u16(p, 4);
}

size_t wp_pack_payload(unsigned int msg_type, const wp_message *m, wp_octet *p)
{
    switch (msg_type) {
    case WP_MSG_HELLO: wp_pack_hello(&m->hello, p); break;
    case WP_MSG_CONFIGURE: wp_pack_configure(&m->configure, p); break;
    case WP_MSG_COMMAND: wp_pack_command(&m->command, p); break;
    case WP_MSG_SENSOR_FRAME: wp_pack_sensor_frame(&m->sensor_frame, p); break;
    case WP_MSG_RIG_HEARTBEAT: wp_pack_rig_heartbeat(&m->rig_heartbeat, p); break;
    case WP_MSG_HELLO_ACK: wp_pack_hello_ack(&m->hello_ack, p); break;
    case WP_MSG_CONFIGURE_ACK: wp_pack_configure_ack(&m->configure_ack, p); break;
    case WP_MSG_CONFIGURE_REFUSED: wp_pack_configure_refused(&m->configure_refused, p); break;
    case WP_MSG_ACTUATOR_FRAME: wp_pack_actuator_frame(&m->actuator_frame, p); break;
    case WP_MSG_FAULT: wp_pack_fault(&m->fault, p); break;
    case WP_MSG_DUT_HEARTBEAT: wp_pack_dut_heartbeat(&m->dut_heartbeat, p); break;
    default: return 0;
    }
    return wp_payload_len(msg_type);
}

size_t wp_unpack_payload(unsigned int msg_type, const wp_octet *p, wp_message *m)
{
    switch (msg_type) {
    case WP_MSG_HELLO: wp_unpack_hello(p, &m->hello); break;
    case WP_MSG_CONFIGURE: wp_unpack_configure(p, &m->configure); break;
    case WP_MSG_COMMAND: wp_unpack_command(p, &m->command); break;
    case WP_MSG_SENSOR_FRAME: wp_unpack_sensor_frame(p, &m->sensor_frame); break;
    case WP_MSG_RIG_HEARTBEAT: wp_unpack_rig_heartbeat(p, &m->rig_heartbeat); break;
    case WP_MSG_HELLO_ACK: wp_unpack_hello_ack(p, &m->hello_ack); break;
    case WP_MSG_CONFIGURE_ACK: wp_unpack_configure_ack(p, &m->configure_ack); break;
    case WP_MSG_CONFIGURE_REFUSED: wp_unpack_configure_refused(p, &m->configure_refused); break;
    case WP_MSG_ACTUATOR_FRAME: wp_unpack_actuator_frame(p, &m->actuator_frame); break;
    case WP_MSG_FAULT: wp_unpack_fault(p, &m->fault); break;
    case WP_MSG_DUT_HEARTBEAT: wp_unpack_dut_heartbeat(p, &m->dut_heartbeat); break;
    default: return 0;
    }
    return wp_payload_len(msg_type);
}

/* ------------------------------------------------------------------------- */
/* Frames                                                                    */
/* ------------------------------------------------------------------------- */

size_t wp_encode(const wp_frame *frame, wp_octet *out, size_t cap)
{
    wp_octet raw[WP_MAX_RAW_LEN];
    unsigned int type = frame->msg_type & 0xFFu;
    size_t plen = wp_payload_len(type);
    size_t body_len = WP_HEADER_LEN + plen;
    size_t n;

    if (plen == 0u || cap < wp_wire_len_for_payload(plen)) {
        return 0;
    }
    put_u8(raw, 0, frame->version);
    put_u8(raw, 1, type);
    put_u32(raw, 2, frame->seq);
    (void)wp_pack_payload(type, &frame->msg, raw + WP_HEADER_LEN);
    put_u16(raw, body_len, wp_crc16(raw, body_len));
    n = wp_cobs_encode(raw, body_len + WP_CRC_LEN, out, cap - 1u);
    if (n == 0u) {
        return 0; /* cannot happen: cap was checked against the worst case */
    }
    out[n] = 0; /* delimiter */
    return n + 1u;
}

size_t wp_encode_msg(unsigned int msg_type, uint_least32_t seq, const wp_message *m, wp_octet *out,
                     size_t cap)
{
    wp_frame f;
    if (msg_type > 0xFFu) {
        return 0;
    }
    f.version = (uint_least8_t)WP_PROTOCOL_VERSION;
    f.msg_type = (uint_least8_t)msg_type;
    f.seq = seq;
    f.msg = *m;
    return wp_encode(&f, out, cap);
}

int wp_decode_raw(const wp_octet *raw, size_t len, wp_frame *frame)
{
    size_t body_len;
    unsigned int version;
    unsigned int type;
    size_t plen;

    if (len < WP_MIN_RAW_LEN) {
        return WP_ERR_RUNT;
    }
    body_len = len - WP_CRC_LEN;
    if (get_u16(raw, body_len) != wp_crc16(raw, body_len)) {
        return WP_ERR_CRC;
    }
    version = get_u8(raw, 0);
    type = get_u8(raw, 1);
    plen = wp_payload_len(type);
    /* Hello / HelloAck are frozen: accepted whatever the version, so the
     * handshake can report a mismatch. The version check precedes the type
     * check: an unknown type of another version is a version mismatch. */
    if (version != WP_PROTOCOL_VERSION && !wp_is_frozen(type)) {
        return WP_ERR_VERSION_MISMATCH;
    }
    if (plen == 0u) {
        return WP_ERR_UNKNOWN_TYPE;
    }
    if (body_len - WP_HEADER_LEN != plen) {
        return WP_ERR_BAD_LENGTH;
    }
    frame->version = (uint_least8_t)version;
    frame->msg_type = (uint_least8_t)type;
    frame->seq = get_u32(raw, 2);
    (void)wp_unpack_payload(type, raw + WP_HEADER_LEN, &frame->msg);
    return WP_OK;
}

int wp_decode_frame(const wp_octet *wire, size_t len, wp_frame *frame)
{
    wp_octet buf[WP_MAX_ENCODED_LEN];
    size_t body_len = len;
    size_t raw_len = 0;
    size_t i;
    int r;

    if (len > 0u && (wire[len - 1u] & 0xFFu) == 0u) {
        body_len = len - 1u; /* the optional delimiter */
    }
    if (body_len > WP_MAX_ENCODED_LEN) {
        return WP_ERR_OVERSIZE;
    }
    for (i = 0; i < body_len; i++) {
        unsigned int b = wire[i] & 0xFFu;
        if (b == 0u) {
            return WP_ERR_COBS; /* a 0x00 inside the frame */
        }
        buf[i] = (wp_octet)b;
    }
    r = wp_cobs_decode(buf, body_len, buf, &raw_len);
    if (r != WP_OK) {
        return r;
    }
    return wp_decode_raw(buf, raw_len, frame);
}
