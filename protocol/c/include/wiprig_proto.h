/*
 * wiprig wire protocol, version 1: C99 implementation for the DUT side
 * (TMS320F2808, TI C2000 compiler) and any host.
 *
 * Normative description: protocol/SPEC.md. Reference implementation: the Rust
 * crate wiprig-protocol (protocol/src). Golden vectors: protocol/vectors/.
 *
 * Frame on the wire (SPEC.md sections 2-4):
 *
 *     COBS( version:u8 | msg_type:u8 | seq:u32 LE | payload | crc:u16 LE ) 0x00
 *
 * Portability rules this code follows (SPEC.md section 15):
 *   - An octet is held in a wp_octet (by default uint_least16_t: one octet per
 *     16-bit word on the C28x, where CHAR_BIT is 16 and there is no uint8_t).
 *     Only the low 8 bits carry data; every octet read is masked with 0xFF and
 *     every octet written has its upper bits zero.
 *   - Buffer sizes are octet counts (the WP_*_LEN constants), never sizeof.
 *   - No struct is ever overlaid on a buffer; every multi-octet field is
 *     assembled with explicit shifts and masks, little-endian.
 *   - No malloc, no floating point, no recursion, no static mutable state
 *     (the decoder's state is the caller's wp_decoder object).
 *   - Signed fields are converted without implementation-defined behaviour:
 *     signed -> unsigned conversion is defined by C (modulo 2^N), and
 *     unsigned -> signed is done arithmetically (see wp_frame.c). The only
 *     assumption is that int_least16_t / int_least32_t can represent -2^15 /
 *     -2^31, i.e. two's complement, which holds on the C28x and every host.
 *
 * Compile-time options (define on the compiler command line or before
 * including this header, identically for every translation unit):
 *   WP_OCTET_T        type holding one octet (default uint_least16_t; e.g.
 *                     uint_least8_t on a host to get byte arrays)
 *   WP_COUNTER_T      type of the decoder counters (default uint_least32_t;
 *                     they wrap modulo its range; uint_least64_t for the Rust
 *                     DecoderStats width)
 *   WP_DECODER_CAPACITY  accumulator size in octets (default
 *                     WP_MAX_ENCODED_LEN = 35, which classifies exactly like
 *                     SPEC.md section 13; smaller values turn long frames into
 *                     "oversize")
 *   WP_CRC_BITWISE    table-free bitwise CRC (no flash for a table)
 *   WP_CRC_NIBBLE     16-entry nibble-table CRC (16 words of flash)
 *                     (default: 256-entry table, 256 words of flash)
 *   WP_CRC16_HOOK(crc, data, len)  function-like macro: route wp_crc16_update
 *                     through a hardware CRC unit; see wp_crc.c.
 *   WP_CONFIG_HEADER  a header (quoted name) included first that may define
 *                     all of the above, e.g. -DWP_CONFIG_HEADER='"wp_config.h"'
 */
#ifndef WIPRIG_PROTO_H
#define WIPRIG_PROTO_H

#include <stddef.h>
#include <stdint.h>

/* Optional project configuration header holding the options above, e.g.
 * -DWP_CONFIG_HEADER='"wp_config.h"' (it may use <stdint.h> / <stddef.h>
 * types; it is included before any option takes its default). */
#ifdef WP_CONFIG_HEADER
#include WP_CONFIG_HEADER
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------------------- */
/* Basic types                                                               */
/* ------------------------------------------------------------------------- */

#ifndef WP_OCTET_T
#define WP_OCTET_T uint_least16_t
#endif
#ifndef WP_COUNTER_T
#define WP_COUNTER_T uint_least32_t
#endif

/** One wire octet in the low 8 bits (upper bits zero when written by this library). */
typedef WP_OCTET_T wp_octet;
/** A decoder counter (wraps modulo its range). */
typedef WP_COUNTER_T wp_counter;

/* ------------------------------------------------------------------------- */
/* Sizes (octets, SPEC.md section 2)                                         */
/* ------------------------------------------------------------------------- */

#define WP_PROTOCOL_VERSION 1u
#define WP_HEADER_LEN 6u
#define WP_CRC_LEN 2u
/** Header + CRC: the shortest raw frame. */
#define WP_MIN_RAW_LEN 8u
/** Largest payload (HelloAck). */
#define WP_MAX_PAYLOAD_LEN 26u
/** Largest raw frame (header + payload + CRC), before COBS. */
#define WP_MAX_RAW_LEN 34u
/** Largest wire frame, COBS overhead and 0x00 delimiter included: an encode buffer of this size always fits. */
#define WP_MAX_FRAME_LEN 36u
/** Largest wire frame without its delimiter: the receive accumulator. */
#define WP_MAX_ENCODED_LEN 35u

#ifndef WP_DECODER_CAPACITY
#define WP_DECODER_CAPACITY WP_MAX_ENCODED_LEN
#endif

/* ------------------------------------------------------------------------- */
/* Message types (SPEC.md section 6)                                         */
/* ------------------------------------------------------------------------- */

#define WP_MSG_HELLO 0x01u
#define WP_MSG_CONFIGURE 0x02u
#define WP_MSG_COMMAND 0x03u
#define WP_MSG_SENSOR_FRAME 0x04u
#define WP_MSG_RIG_HEARTBEAT 0x05u
#define WP_MSG_HELLO_ACK 0x81u
#define WP_MSG_CONFIGURE_ACK 0x82u
#define WP_MSG_CONFIGURE_REFUSED 0x83u
#define WP_MSG_ACTUATOR_FRAME 0x84u
#define WP_MSG_FAULT 0x85u
#define WP_MSG_DUT_HEARTBEAT 0x86u
/** Top bit of the type code: set for DUT -> rig messages. */
#define WP_MSG_DIR_DUT_TO_RIG 0x80u

/* Payload lengths; wire length = payload + 10. */
#define WP_HELLO_PAYLOAD_LEN 18u
#define WP_CONFIGURE_PAYLOAD_LEN 20u
#define WP_COMMAND_PAYLOAD_LEN 4u
#define WP_SENSOR_FRAME_PAYLOAD_LEN 18u
#define WP_RIG_HEARTBEAT_PAYLOAD_LEN 4u
#define WP_HELLO_ACK_PAYLOAD_LEN 26u
#define WP_CONFIGURE_ACK_PAYLOAD_LEN 2u
#define WP_CONFIGURE_REFUSED_PAYLOAD_LEN 2u
#define WP_ACTUATOR_FRAME_PAYLOAD_LEN 18u
#define WP_FAULT_PAYLOAD_LEN 6u
#define WP_DUT_HEARTBEAT_PAYLOAD_LEN 6u

#define WP_HELLO_WIRE_LEN 28u
#define WP_CONFIGURE_WIRE_LEN 30u
#define WP_COMMAND_WIRE_LEN 14u
#define WP_SENSOR_FRAME_WIRE_LEN 28u
#define WP_RIG_HEARTBEAT_WIRE_LEN 14u
#define WP_HELLO_ACK_WIRE_LEN 36u
#define WP_CONFIGURE_ACK_WIRE_LEN 12u
#define WP_CONFIGURE_REFUSED_WIRE_LEN 12u
#define WP_ACTUATOR_FRAME_WIRE_LEN 28u
#define WP_FAULT_WIRE_LEN 16u
#define WP_DUT_HEARTBEAT_WIRE_LEN 16u

/** HelloAck.firmware_name length (octets). */
#define WP_FIRMWARE_NAME_LEN 16u

/* ------------------------------------------------------------------------- */
/* Codes and bitmasks (SPEC.md section 9)                                    */
/* ------------------------------------------------------------------------- */

/* 9.1 status flags (ActuatorFrame.status, DutHeartbeat.status) */
#define WP_STATUS_RUNNING 0x0001u
#define WP_STATUS_SATURATED 0x0002u
#define WP_STATUS_SAFE_STATE 0x0004u
#define WP_STATUS_HFMC_ACTIVE 0x0008u
#define WP_STATUS_BIAS_CALIBRATING 0x0010u
#define WP_STATUS_HFMC_ENABLED 0x0020u
#define WP_STATUS_SEQ_GAP 0x0040u
#define WP_STATUS_OVERRUN 0x0080u
#define WP_STATUS_FAULT_LATCHED 0x0100u

/* 9.2 capabilities (HelloAck.capabilities) */
#define WP_CAP_CONFIGURE 0x00000001UL
#define WP_CAP_HFMC 0x00000002UL
#define WP_CAP_OBSERVER_SELECT 0x00000004UL
#define WP_CAP_OBSERVER_POLE 0x00000008UL
#define WP_CAP_H_GAIN 0x00000010UL
#define WP_CAP_DEAD_ZONE 0x00000020UL
#define WP_CAP_TELEMETRY_FD 0x00000040UL
#define WP_CAP_TELEMETRY_TILT 0x00000080UL
#define WP_CAP_TELEMETRY_PHI_REF 0x00000100UL
#define WP_CAP_HEARTBEAT 0x00000200UL
#define WP_CAP_BIAS_CALIBRATION 0x00000400UL

/* 9.3 Configure field numbers (ConfigureRefused.field) and mask bits */
#define WP_CFG_FIELD_HFMC_ENABLED 0u
#define WP_CFG_FIELD_OBSERVER 1u
#define WP_CFG_FIELD_H_GAIN 2u
#define WP_CFG_FIELD_DEAD_ZONE 3u
#define WP_CFG_FIELD_OBSERVER_POLE 4u
/** ConfigureRefused.field when no single field is to blame. */
#define WP_CFG_FIELD_NONE 0xFFu
#define WP_CFG_HFMC_ENABLED 0x0001u
#define WP_CFG_OBSERVER 0x0002u
#define WP_CFG_H_GAIN 0x0004u
#define WP_CFG_DEAD_ZONE 0x0008u
#define WP_CFG_OBSERVER_POLE 0x0010u
/** Every field_mask bit this version defines; the others are reserved. */
#define WP_CFG_KNOWN 0x001Fu

/* 9.4 observer */
#define WP_OBSERVER_MOMENT 0u
#define WP_OBSERVER_MIN_NORM 1u
#define WP_OBSERVER_WHEEL_ROW 2u

/* 9.5 command kinds */
#define WP_CMD_START 1u
#define WP_CMD_STOP 2u
#define WP_CMD_RESET 3u

/* 9.6 refuse reasons */
#define WP_REFUSE_UNSPECIFIED 0u
#define WP_REFUSE_UNSUPPORTED 1u
#define WP_REFUSE_OUT_OF_RANGE 2u
#define WP_REFUSE_INCONSISTENT 3u
#define WP_REFUSE_BUSY 4u
#define WP_REFUSE_NOT_READY 5u

/* 9.7 fault codes */
#define WP_FAULT_UNSPECIFIED 0u
#define WP_FAULT_SENSOR_TIMEOUT 1u
#define WP_FAULT_TILT_LIMIT 2u
#define WP_FAULT_OVERRUN 3u
#define WP_FAULT_BAD_SENSOR 4u
#define WP_FAULT_PROTOCOL 5u
#define WP_FAULT_INTERNAL 6u

/* 9.8 hello status */
#define WP_HELLO_OK 0u
#define WP_HELLO_VERSION_UNSUPPORTED 1u
#define WP_HELLO_RATE_UNSUPPORTED 2u
#define WP_HELLO_SCALE_UNSUPPORTED 3u

/* Section 12 timing constants */
#define WP_HEARTBEAT_INTERVAL_MS 100u
#define WP_LINK_TIMEOUT_MS 1000u
#define WP_DEFAULT_WATCHDOG_MS 100u
#define WP_HANDSHAKE_REPLY_TIMEOUT_MS 200u
#define WP_HANDSHAKE_ATTEMPTS 5u

/* ------------------------------------------------------------------------- */
/* Result codes                                                              */
/* ------------------------------------------------------------------------- */

/*
 * Negative codes WP_ERR_OVERSIZE .. WP_ERR_BAD_LENGTH are the rejection
 * classes of SPEC.md section 13, in check order; each has its own counter in
 * wp_decoder_stats.
 */
enum {
    WP_OK = 0,
    /** Decoder: no frame completed by this octet (also: an empty chunk). */
    WP_PENDING = 1,
    WP_ERR_OVERSIZE = -1,
    WP_ERR_COBS = -2,
    WP_ERR_RUNT = -3,
    WP_ERR_CRC = -4,
    WP_ERR_VERSION_MISMATCH = -5,
    WP_ERR_UNKNOWN_TYPE = -6,
    WP_ERR_BAD_LENGTH = -7
};

/**
 * Short name of a result code: "ok", "pending", and for rejections the
 * classification used in vectors/invalid.txt ("oversize", "cobs", "runt",
 * "crc", "version_mismatch", "unknown_type", "bad_length"); "?" otherwise.
 */
const char *wp_result_name(int result);

/* ------------------------------------------------------------------------- */
/* Messages (SPEC.md section 8). Fields in wire order; reserved octets are   */
/* not represented (always sent as 0, ignored on receipt). Unsigned fields   */
/* declared uint_least8_t / uint_least16_t may be wider than the wire field  */
/* on some targets: only the low 8 / 16 bits are sent.                       */
/* ------------------------------------------------------------------------- */

/** 0x01 Hello, rig -> DUT (frozen layout). */
typedef struct {
    uint_least8_t protocol_version;
    uint_least32_t sample_rate_hz;
    uint_least32_t encoder_counts_per_rev;
    uint_least32_t gyro_nrad_s_per_lsb;
    uint_least32_t accel_nm_s2_per_lsb;
} wp_hello;

/**
 * 0x02 Configure, rig -> DUT.
 *
 * field_mask says which values are meant (WP_CFG_*). On unpack, reserved mask
 * bits are dropped, the values of fields whose bit is clear are set to 0 and
 * hfmc_enabled is normalised to 0/1 (a received non-zero octet is true). On
 * pack, reserved mask bits and the values of unmasked fields are sent as 0 and
 * hfmc_enabled is sent as 0/1. This matches the Rust crate, whose Configure
 * has one Option per field.
 */
typedef struct {
    uint_least16_t field_mask;
    uint_least8_t hfmc_enabled;
    uint_least8_t observer;
    int_least32_t h_gain_urad_per_ns;
    uint_least32_t dead_zone_lower_mn;
    uint_least32_t dead_zone_upper_mn;
    int_least32_t observer_pole_mrad_s;
} wp_configure;

/** 0x03 Command, rig -> DUT. */
typedef struct {
    uint_least8_t kind;
    uint_least16_t watchdog_ms;
} wp_command;

/** 0x04 SensorFrame, rig -> DUT. */
typedef struct {
    int_least32_t encoder_left;
    int_least32_t encoder_right;
    int_least16_t gyro;
    int_least16_t accel_x;
    int_least16_t accel_z;
    uint_least32_t rig_tick_us;
} wp_sensor_frame;

/** 0x05 RigHeartbeat, rig -> DUT. */
typedef struct {
    uint_least32_t uptime_ms;
} wp_rig_heartbeat;

/** 0x81 HelloAck, DUT -> rig (frozen layout). */
typedef struct {
    uint_least8_t protocol_version;
    uint_least8_t status;
    /** Printable ASCII, zero-padded; one octet per element (low 8 bits). */
    wp_octet firmware_name[WP_FIRMWARE_NAME_LEN];
    uint_least8_t firmware_major;
    uint_least8_t firmware_minor;
    uint_least16_t firmware_patch;
    uint_least32_t capabilities;
} wp_hello_ack;

/** 0x82 ConfigureAck, DUT -> rig. */
typedef struct {
    uint_least16_t applied_mask;
} wp_configure_ack;

/** 0x83 ConfigureRefused, DUT -> rig. */
typedef struct {
    uint_least8_t reason;
    /** Field number (WP_CFG_FIELD_*), or WP_CFG_FIELD_NONE. */
    uint_least8_t field;
} wp_configure_refused;

/** 0x84 ActuatorFrame, DUT -> rig. */
typedef struct {
    int_least16_t motor_left_mv;
    int_least16_t motor_right_mv;
    int_least32_t fd_hat_mn;
    int_least32_t theta_hat_urad;
    int_least32_t phi_ref_urad;
    uint_least16_t status;
} wp_actuator_frame;

/** 0x85 Fault, DUT -> rig. */
typedef struct {
    uint_least8_t code;
    uint_least32_t detail;
} wp_fault;

/** 0x86 DutHeartbeat, DUT -> rig. */
typedef struct {
    uint_least32_t uptime_ms;
    uint_least16_t status;
} wp_dut_heartbeat;

/** Any message; which member is meant is given by the message type. */
typedef union {
    wp_hello hello;
    wp_configure configure;
    wp_command command;
    wp_sensor_frame sensor_frame;
    wp_rig_heartbeat rig_heartbeat;
    wp_hello_ack hello_ack;
    wp_configure_ack configure_ack;
    wp_configure_refused configure_refused;
    wp_actuator_frame actuator_frame;
    wp_fault fault;
    wp_dut_heartbeat dut_heartbeat;
} wp_message;

/** A frame: header fields plus the message. */
typedef struct {
    /** Header version; WP_PROTOCOL_VERSION except for a decoded Hello/HelloAck of another version. */
    uint_least8_t version;
    /** WP_MSG_*: selects the member of msg. */
    uint_least8_t msg_type;
    uint_least32_t seq;
    wp_message msg;
} wp_frame;

/* ------------------------------------------------------------------------- */
/* Message type information                                                  */
/* ------------------------------------------------------------------------- */

/** Payload octets of a type, or 0 if this version does not define it. */
size_t wp_payload_len(unsigned int msg_type);
/** Wire octets of a type (COBS overhead and delimiter included), or 0 if undefined. */
size_t wp_wire_len(unsigned int msg_type);
/** Worst-case wire octets of a frame with a payload of payload_len octets (exact below 246). */
size_t wp_wire_len_for_payload(size_t payload_len);
/** 1 for the frozen types (Hello, HelloAck), which decode whatever their header version. */
int wp_is_frozen(unsigned int msg_type);
/** Name as in SPEC.md and the vectors ("SensorFrame", ...), or NULL if undefined. */
const char *wp_msg_type_name(unsigned int msg_type);

/* ------------------------------------------------------------------------- */
/* CRC-16/IBM-3740 (SPEC.md section 3): poly 0x1021, init 0xFFFF, no         */
/* reflection, xorout 0, check value 0x29B1.                                 */
/* ------------------------------------------------------------------------- */

#define WP_CRC16_INIT 0xFFFFu
#define WP_CRC16_CHECK 0x29B1u

/** Continues a CRC over len octets (low 8 bits of each). Start with WP_CRC16_INIT. */
uint_least16_t wp_crc16_update(uint_least16_t crc, const wp_octet *data, size_t len);
/** The software CRC this build selected (table, nibble or bitwise), whether or not a hook is set. */
uint_least16_t wp_crc16_update_sw(uint_least16_t crc, const wp_octet *data, size_t len);
/** CRC of len octets: wp_crc16_update(WP_CRC16_INIT, data, len). */
uint_least16_t wp_crc16(const wp_octet *data, size_t len);
/** 1 if wp_crc16 of ASCII "123456789" is 0x29B1 (call at start-up when a hook is used). */
int wp_crc16_self_test(void);
/** "table", "nibble", "bitwise" or "hook": what wp_crc16_update runs in this build. */
const char *wp_crc16_variant(void);

/* ------------------------------------------------------------------------- */
/* COBS (SPEC.md section 4)                                                  */
/* ------------------------------------------------------------------------- */

/** Worst-case COBS output for raw_len octets, delimiter included (corncobs::max_encoded_len). */
size_t wp_cobs_max_encoded_len(size_t raw_len);
/**
 * COBS-encodes len octets into out (capacity cap), *without* the delimiter.
 * Returns the octets written (at least 1), or 0 if cap is too small.
 * in and out must not overlap.
 */
size_t wp_cobs_encode(const wp_octet *in, size_t len, wp_octet *out, size_t cap);
/**
 * COBS-decodes one frame body (len octets, no delimiter) into out, which needs
 * room for len octets and may be the same buffer as in (decoding in place).
 * Returns WP_OK with *out_len set, or WP_ERR_COBS if a code octet is 0x00 or
 * announces more octets than remain.
 */
int wp_cobs_decode(const wp_octet *in, size_t len, wp_octet *out, size_t *out_len);

/* ------------------------------------------------------------------------- */
/* Payload pack / unpack: exactly the type's payload length, no header.      */
/* ------------------------------------------------------------------------- */

void wp_pack_hello(const wp_hello *m, wp_octet *payload);
void wp_pack_configure(const wp_configure *m, wp_octet *payload);
void wp_pack_command(const wp_command *m, wp_octet *payload);
void wp_pack_sensor_frame(const wp_sensor_frame *m, wp_octet *payload);
void wp_pack_rig_heartbeat(const wp_rig_heartbeat *m, wp_octet *payload);
void wp_pack_hello_ack(const wp_hello_ack *m, wp_octet *payload);
void wp_pack_configure_ack(const wp_configure_ack *m, wp_octet *payload);
void wp_pack_configure_refused(const wp_configure_refused *m, wp_octet *payload);
void wp_pack_actuator_frame(const wp_actuator_frame *m, wp_octet *payload);
void wp_pack_fault(const wp_fault *m, wp_octet *payload);
void wp_pack_dut_heartbeat(const wp_dut_heartbeat *m, wp_octet *payload);

void wp_unpack_hello(const wp_octet *payload, wp_hello *m);
void wp_unpack_configure(const wp_octet *payload, wp_configure *m);
void wp_unpack_command(const wp_octet *payload, wp_command *m);
void wp_unpack_sensor_frame(const wp_octet *payload, wp_sensor_frame *m);
void wp_unpack_rig_heartbeat(const wp_octet *payload, wp_rig_heartbeat *m);
void wp_unpack_hello_ack(const wp_octet *payload, wp_hello_ack *m);
void wp_unpack_configure_ack(const wp_octet *payload, wp_configure_ack *m);
void wp_unpack_configure_refused(const wp_octet *payload, wp_configure_refused *m);
void wp_unpack_actuator_frame(const wp_octet *payload, wp_actuator_frame *m);
void wp_unpack_fault(const wp_octet *payload, wp_fault *m);
void wp_unpack_dut_heartbeat(const wp_octet *payload, wp_dut_heartbeat *m);

/** Packs the msg_type member of m; returns the payload length, or 0 if the type is undefined. */
size_t wp_pack_payload(unsigned int msg_type, const wp_message *m, wp_octet *payload);
/** Unpacks into the msg_type member of m; returns the payload length, or 0 if the type is undefined. */
size_t wp_unpack_payload(unsigned int msg_type, const wp_octet *payload, wp_message *m);

/* ------------------------------------------------------------------------- */
/* Frames                                                                    */
/* ------------------------------------------------------------------------- */

/**
 * Encodes a complete wire frame (COBS and the trailing 0x00 included) into out
 * (capacity cap octets; WP_MAX_FRAME_LEN always fits). Uses frame->version as
 * the header version. Returns the octets written (= wp_wire_len(type)), or 0
 * if the type is undefined or cap is too small (nothing useful is written).
 */
size_t wp_encode(const wp_frame *frame, wp_octet *out, size_t cap);
/** wp_encode with header version WP_PROTOCOL_VERSION. */
size_t wp_encode_msg(unsigned int msg_type, uint_least32_t seq, const wp_message *m, wp_octet *out,
                     size_t cap);
/**
 * Checks and parses a raw (COBS-decoded) frame: runt, CRC, version, type,
 * payload length, in that order. Returns WP_OK and fills *frame, or a
 * WP_ERR_* code (frame untouched).
 */
int wp_decode_raw(const wp_octet *raw, size_t len, wp_frame *frame);
/**
 * Decodes one complete wire frame: the COBS octets, optionally followed by the
 * single 0x00 delimiter (like the Rust decode_frame). A 0x00 anywhere else is
 * WP_ERR_COBS; more than WP_MAX_ENCODED_LEN octets before the delimiter is
 * WP_ERR_OVERSIZE. For streams use wp_decoder.
 */
int wp_decode_frame(const wp_octet *wire, size_t len, wp_frame *frame);

/* ------------------------------------------------------------------------- */
/* Streaming decoder (SPEC.md section 13; the Rust Decoder / DecoderStats)    */
/* ------------------------------------------------------------------------- */

/**
 * Counters; every 0x00 fed ends exactly one chunk, counted in exactly one of
 * frames, empty or an error counter, so
 * frames + empty + errors = delimiters fed (modulo the counter range).
 */
typedef struct {
    wp_counter bytes;            /**< octets fed, delimiters included */
    wp_counter frames;           /**< valid frames */
    wp_counter empty;            /**< empty chunks (two 0x00 in a row); not an error */
    wp_counter oversize;         /**< chunk longer than the accumulator */
    wp_counter cobs_errors;      /**< invalid COBS */
    wp_counter runts;            /**< shorter than header + CRC after COBS */
    wp_counter crc_errors;       /**< CRC mismatch */
    wp_counter version_mismatch; /**< other version, not Hello/HelloAck */
    wp_counter unknown_type;     /**< undefined msg_type */
    wp_counter bad_length;       /**< payload length wrong for the type */
} wp_decoder_stats;

/** Decoder state: the accumulator, its fill, the overflow flag, the counters. Treat as opaque except stats. */
typedef struct {
    wp_octet buf[WP_DECODER_CAPACITY];
    size_t len;
    /** The current chunk outgrew buf: octets are dropped until the next 0x00. */
    int overflow;
    wp_decoder_stats stats;
} wp_decoder;

/** Empties the accumulator and zeroes the counters. */
void wp_decoder_init(wp_decoder *d);
/**
 * Feeds one received octet (only its low 8 bits are used, so a raw SCIRXBUF
 * read may be passed). Returns WP_PENDING unless the octet was a 0x00 ending a
 * non-empty chunk; then WP_OK with the frame in *out, or the WP_ERR_* class of
 * the rejected chunk (also counted). out may be NULL (frames only counted).
 * Decodes COBS in place in the accumulator; call from the SCI receive ISR or a
 * loop that drains the FIFO.
 */
int wp_decoder_feed(wp_decoder *d, wp_octet octet, wp_frame *out);
/**
 * Called by wp_decoder_push for every non-empty chunk ended: result WP_OK with
 * the frame, or a WP_ERR_* code with frame NULL.
 */
typedef void (*wp_decoder_fn)(void *ctx, int result, const wp_frame *frame);
/** Feeds len octets; calls fn (if not NULL) for each chunk ended, in order. */
void wp_decoder_push(wp_decoder *d, const wp_octet *data, size_t len, wp_decoder_fn fn, void *ctx);
/** Drops the partial chunk (as if a 0x00 had been seen) without counting it. */
void wp_decoder_clear(wp_decoder *d);
/** Zeroes the counters, keeping the partial chunk. */
void wp_decoder_reset_stats(wp_decoder *d);
/** Octets held in the accumulator for the current chunk. */
size_t wp_decoder_pending(const wp_decoder *d);
/** All rejected chunks together. */
wp_counter wp_stats_errors(const wp_decoder_stats *s);
/** Chunks ended (= 0x00 octets fed): frames + empty + errors. */
wp_counter wp_stats_delimiters(const wp_decoder_stats *s);

/* ------------------------------------------------------------------------- */
/* Link budget (SPEC.md section 14), integer only                            */
/* ------------------------------------------------------------------------- */

/** UART bits per octet, 8N1. */
#define WP_UART_BITS_PER_OCTET 10u
/** Wire octets per control cycle: one SensorFrame rig -> DUT, one ActuatorFrame back. */
#define WP_CONTROL_RIG_TO_DUT_OCTETS WP_SENSOR_FRAME_WIRE_LEN
#define WP_CONTROL_DUT_TO_RIG_OCTETS WP_ACTUATOR_FRAME_WIRE_LEN

/** octets_per_cycle * 10 * loop_rate_hz, bit/s (the Rust min_baud); cannot overflow (< 2^52). */
uint_least64_t wp_required_bps(uint_least32_t loop_rate_hz, uint_least16_t octets_per_cycle);
/** baud - required (negative when the direction does not fit). */
int_least64_t wp_margin_bps(uint_least32_t baud, uint_least32_t loop_rate_hz, uint_least16_t octets_per_cycle);
/** 1 if required <= baud. */
int wp_link_fits(uint_least32_t baud, uint_least32_t loop_rate_hz, uint_least16_t octets_per_cycle);
/** Margin of the tighter direction of the standard control loop (both directions 28 octets). */
int_least64_t wp_control_loop_margin_bps(uint_least32_t baud, uint_least32_t loop_rate_hz);
/** 1 if both directions of the standard control loop fit. */
int wp_control_loop_fits(uint_least32_t baud, uint_least32_t loop_rate_hz);

#ifdef __cplusplus
}
#endif

#endif /* WIPRIG_PROTO_H */
