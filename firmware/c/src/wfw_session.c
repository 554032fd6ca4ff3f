/*
 * wfw_session.c: the protocol session, function by function firmware/src/session.rs.
 */
#include "wfw_session.h"

#ifndef WFW_GAINS_HEADER
#define WFW_GAINS_HEADER "wiprig_gains.h"
#endif
#include WFW_GAINS_HEADER

static uint64_t sat_sub(uint64_t a, uint64_t b)
{
    return a > b ? a - b : 0u;
}

/* round(v * scale / 2^q), saturated into [lo, hi] (session.rs to_i32 / to_i16). */
static int64_t to_units(int32_t v, int q, int64_t scale, int64_t lo, int64_t hi)
{
    int64_t r = q_shr_round((int64_t)v * scale, q);
    return r < lo ? lo : (r > hi ? hi : r);
}

/* A force in Q qbits (N) as mN, negative values as 0. */
static uint_least32_t to_mn(int32_t v, int qbits)
{
    int64_t mn = q_shr_round((int64_t)v * 1000, qbits);
    return mn > 0 ? (uint_least32_t)mn : 0u;
}

void wfw_outbox_clear(wfw_outbox *o)
{
    o->len = 0;
}

void wfw_default_settings(wfw_settings *s)
{
    /* The design header's HFMC defaults (HfmcConfig of the Rust build), in the wire's units:
     * H in urad/(N s), the dead zone in mN. */
    s->hfmc_enabled = WIPRIG_HFMC_ENABLED != 0;
    s->h_urad_per_ns =
        (int_least32_t)q_shr_round((int64_t)WIPRIG_HFMC_H_Q * 1000000, WIPRIG_HFMC_H_QBITS);
    s->dead_zone_lower_mn =
        to_mn(WIPRIG_HFMC_DEAD_ZONE_LOWER_Q, WIPRIG_HFMC_DEAD_ZONE_LOWER_QBITS);
    s->dead_zone_upper_mn =
        to_mn(WIPRIG_HFMC_DEAD_ZONE_UPPER_Q, WIPRIG_HFMC_DEAD_ZONE_UPPER_QBITS);
    s->observer = WIPRIG_DESIGN_OBSERVER_CHOICE;
    /* The design header's pole (rad/s, Q WIPRIG_OBS_POLE_QBITS) in mrad/s. */
    s->observer_pole_mrad_s =
        (int_least32_t)q_shr_round((int64_t)WIPRIG_OBS_POLE_Q * 1000, WIPRIG_OBS_POLE_QBITS);
}

void wfw_session_init(wfw_session *s, const wfw_settings *defaults)
{
    s->defaults = *defaults;
    s->settings = *defaults;
    s->state = WFW_UNLINKED;
    s->have_controller = 0;
    s->rate_hz = 0;
    s->encoder_counts_per_rev = 0;
    s->gyro_nrad_s_per_lsb = 0;
    s->accel_nm_s2_per_lsb = 0;
    s->watchdog_us = (uint64_t)WP_DEFAULT_WATCHDOG_MS * 1000u;
    s->have_last_rig_seq = 0;
    s->last_rig_seq = 0;
    s->seq_gap = 0;
    s->fault_latched = 0;
    s->last_rx_us = 0;
    s->last_tx_us = 0;
    s->last_sensor_us = 0;
    s->have_unlinked_fault = 0;
    s->last_unlinked_fault_us = 0;
}

uint_least32_t wfw_capabilities(void)
{
    return WP_CAP_CONFIGURE | WP_CAP_HFMC | WP_CAP_OBSERVER_SELECT | WP_CAP_OBSERVER_POLE |
           WP_CAP_H_GAIN | WP_CAP_DEAD_ZONE | WP_CAP_TELEMETRY_FD | WP_CAP_TELEMETRY_TILT |
           WP_CAP_TELEMETRY_PHI_REF | WP_CAP_HEARTBEAT | WP_CAP_BIAS_CALIBRATION;
}

static void send(wfw_session *s, uint64_t now_us, wfw_outbox *out, unsigned int type,
                 uint_least32_t seq, const wp_message *m)
{
    size_t n;
    s->last_tx_us = now_us;
    /* The CRC inside wp_encode_msg is the protocol library's table (the F2808 has no VCU;
     * on a device with one, WP_CRC16_HOOK routes it to the VCU CRC16 instructions). */
    n = wp_encode_msg(type, seq, m, out->buf + out->len, WFW_OUTBOX_CAP - out->len);
    if (n == 0u) {
        out->dropped++;
        return;
    }
    out->len += n;
    out->frames++;
}

static void fault(wfw_session *s, uint64_t now_us, wfw_outbox *out, unsigned int code,
                  uint_least32_t detail)
{
    wp_message m;
    s->fault_latched = 1;
    m.fault.code = (uint_least8_t)code;
    m.fault.detail = detail;
    send(s, now_us, out, WP_MSG_FAULT, s->have_last_rig_seq ? s->last_rig_seq : 0u, &m);
}

static void controller_params(const wfw_session *s, wfw_params *p)
{
    p->rate_hz = s->rate_hz;
    p->encoder_counts_per_rev = s->encoder_counts_per_rev;
    p->gyro_nrad_s_per_lsb = s->gyro_nrad_s_per_lsb;
    p->accel_nm_s2_per_lsb = s->accel_nm_s2_per_lsb;
    p->hfmc_enabled = s->settings.hfmc_enabled;
    p->h_urad_per_ns = s->settings.h_urad_per_ns;
    p->dead_zone_lower_mn = s->settings.dead_zone_lower_mn;
    p->dead_zone_upper_mn = s->settings.dead_zone_upper_mn;
    p->observer = s->settings.observer;
    p->observer_pole_mrad_s = s->settings.observer_pole_mrad_s;
}

/* Rebuilds the controller from the current settings (after Configure or Reset). */
static void rebuild(wfw_session *s)
{
    if (s->have_controller) {
        wfw_params p;
        controller_params(s, &p);
        wfw_controller_configure(&s->controller, &p);
    }
}

static void reset_to_defaults(wfw_session *s)
{
    s->settings = s->defaults;
    s->fault_latched = 0;
    s->seq_gap = 0;
    rebuild(s);
    if (s->state != WFW_UNLINKED) {
        s->state = WFW_IDLE;
    }
}

static unsigned int accept_hello(wfw_session *s, const wp_hello *h)
{
    if (h->protocol_version != WP_PROTOCOL_VERSION) {
        return WP_HELLO_VERSION_UNSUPPORTED;
    }
    if (h->sample_rate_hz == 0u || h->sample_rate_hz > WFW_MAX_RATE_HZ) {
        return WP_HELLO_RATE_UNSUPPORTED;
    }
    /* GainSchedule: the gains table is the design header's, for one rate only (the Rust
     * firmware designs at whatever rate the rig announces; a DSP cannot). */
    if (h->sample_rate_hz != (uint_least32_t)WIPRIG_DESIGN_RATE_HZ) {
        return WP_HELLO_RATE_UNSUPPORTED;
    }
    if (h->encoder_counts_per_rev == 0u || h->gyro_nrad_s_per_lsb == 0u ||
        h->accel_nm_s2_per_lsb == 0u) {
        return WP_HELLO_SCALE_UNSUPPORTED;
    }
    s->rate_hz = h->sample_rate_hz;
    s->encoder_counts_per_rev = h->encoder_counts_per_rev;
    s->gyro_nrad_s_per_lsb = h->gyro_nrad_s_per_lsb;
    s->accel_nm_s2_per_lsb = h->accel_nm_s2_per_lsb;
    s->have_controller = 1;
    rebuild(s);
    return WP_HELLO_OK;
}

static void on_hello(wfw_session *s, const wp_hello *h, uint_least32_t seq, uint64_t now_us,
                     wfw_outbox *out)
{
    static const char name[] = WFW_FIRMWARE_NAME;
    wp_message m;
    unsigned int status, i;
    /* Any Hello starts over: motors off, Reset semantics. */
    reset_to_defaults(s);
    s->state = WFW_UNLINKED;
    status = accept_hello(s, h);
    if (status == WP_HELLO_OK) {
        s->state = WFW_IDLE;
    }
    m.hello_ack.protocol_version = (uint_least8_t)WP_PROTOCOL_VERSION;
    m.hello_ack.status = (uint_least8_t)status;
    for (i = 0; i < WP_FIRMWARE_NAME_LEN; i++) {
        m.hello_ack.firmware_name[i] =
            (wp_octet)((i < sizeof name - 1u) ? ((unsigned int)name[i] & 0xFFu) : 0u);
    }
    m.hello_ack.firmware_major = (uint_least8_t)WFW_FIRMWARE_MAJOR;
    m.hello_ack.firmware_minor = (uint_least8_t)WFW_FIRMWARE_MINOR;
    m.hello_ack.firmware_patch = (uint_least16_t)WFW_FIRMWARE_PATCH;
    m.hello_ack.capabilities = wfw_capabilities();
    send(s, now_us, out, WP_MSG_HELLO_ACK, seq, &m);
}

static unsigned int refuse(wp_message *m, unsigned int reason, unsigned int field)
{
    m->configure_refused.reason = (uint_least8_t)reason;
    m->configure_refused.field = (uint_least8_t)field;
    return WP_MSG_CONFIGURE_REFUSED;
}

/* session.rs on_configure: every meant field is checked into a copy, applied only if all pass.
 * Every field of this protocol version is supported in fixed point (no refusal for that). */
static unsigned int on_configure(wfw_session *s, const wp_configure *c, wp_message *m)
{
    wfw_settings next;
    unsigned int mask = c->field_mask;
    switch (s->state) {
    case WFW_UNLINKED:
        return refuse(m, WP_REFUSE_NOT_READY, WP_CFG_FIELD_NONE);
    case WFW_RUNNING:
    case WFW_SAFE:
        return refuse(m, WP_REFUSE_BUSY, WP_CFG_FIELD_NONE);
    default:
        break;
    }
    next = s->settings;
    if (mask & WP_CFG_HFMC_ENABLED) {
        next.hfmc_enabled = c->hfmc_enabled != 0u;
    }
    if (mask & WP_CFG_OBSERVER) {
        switch (c->observer) {
        case WP_OBSERVER_MOMENT:
            next.observer = WFW_OBSERVER_MOMENT;
            break;
        case WP_OBSERVER_MIN_NORM:
            next.observer = WFW_OBSERVER_MIN_NORM;
            break;
        case WP_OBSERVER_WHEEL_ROW:
            next.observer = WFW_OBSERVER_WHEEL_ROW;
            break;
        default:
            return refuse(m, WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_OBSERVER);
        }
    }
    if (mask & WP_CFG_H_GAIN) {
        /* H must be negative for the robot to yield (F_d is positive toward -x). */
        if (c->h_gain_urad_per_ns < -WFW_MAX_ABS_H_URAD_PER_NS || c->h_gain_urad_per_ns > 0) {
            return refuse(m, WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_H_GAIN);
        }
        next.h_urad_per_ns = c->h_gain_urad_per_ns;
    }
    if (mask & WP_CFG_DEAD_ZONE) {
        if (c->dead_zone_upper_mn < c->dead_zone_lower_mn) {
            return refuse(m, WP_REFUSE_INCONSISTENT, WP_CFG_FIELD_DEAD_ZONE);
        }
        next.dead_zone_lower_mn = c->dead_zone_lower_mn;
        next.dead_zone_upper_mn = c->dead_zone_upper_mn;
    }
    if (mask & WP_CFG_OBSERVER_POLE) {
        /* On the wire the pole is the (negative) eigenvalue; internally its magnitude. */
        int_least32_t pole = c->observer_pole_mrad_s;
        if (!(pole < 0 && pole >= -WFW_MAX_POLE_MRAD_S)) {
            return refuse(m, WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_OBSERVER_POLE);
        }
        next.observer_pole_mrad_s = -pole;
    }
    s->settings = next;
    rebuild(s);
    m->configure_ack.applied_mask = (uint_least16_t)(mask & WP_CFG_KNOWN);
    return WP_MSG_CONFIGURE_ACK;
}

static void on_command(wfw_session *s, const wp_command *c, uint64_t now_us)
{
    if (s->state == WFW_UNLINKED) {
        return;
    }
    if (c->kind == WP_CMD_START && s->state == WFW_IDLE) {
        if (s->have_controller) {
            wfw_controller_reset(&s->controller);
        }
        s->watchdog_us =
            (uint64_t)(c->watchdog_ms == 0u ? WP_DEFAULT_WATCHDOG_MS : c->watchdog_ms) * 1000u;
        s->last_sensor_us = now_us;
        s->state = WFW_RUNNING;
    } else if (c->kind == WP_CMD_STOP && s->state == WFW_RUNNING) {
        s->state = WFW_IDLE;
    } else if (c->kind == WP_CMD_RESET) {
        reset_to_defaults(s);
    }
}

static void on_sensors(wfw_session *s, const wp_sensor_frame *sf, uint_least32_t seq,
                       uint64_t now_us, wfw_outbox *out)
{
    wp_message m;
    wp_actuator_frame *a = &m.actuator_frame;
    uint_least16_t status = 0;
    if (s->state == WFW_UNLINKED) {
        /* SPEC 10.3: no reply; at most one Protocol fault per second. */
        if (!s->have_unlinked_fault || sat_sub(now_us, s->last_unlinked_fault_us) >= 1000000u) {
            s->have_unlinked_fault = 1;
            s->last_unlinked_fault_us = now_us;
            fault(s, now_us, out, WP_FAULT_PROTOCOL, 0x04u);
        }
        return;
    }
    s->last_sensor_us = now_us;
    if (s->settings.hfmc_enabled) {
        status |= WP_STATUS_HFMC_ENABLED;
    }
    if (s->seq_gap) {
        status |= WP_STATUS_SEQ_GAP;
    }
    if (s->fault_latched) {
        status |= WP_STATUS_FAULT_LATCHED;
    }
    s->seq_gap = 0;
    a->motor_left_mv = 0;
    a->motor_right_mv = 0;
    a->fd_hat_mn = 0;
    a->theta_hat_urad = 0;
    a->phi_ref_urad = 0;
    if (s->state == WFW_RUNNING && s->have_controller) {
        wfw_raw raw;
        wfw_output o;
        int_least16_t mv;
        raw.encoder_left = sf->encoder_left;
        raw.encoder_right = sf->encoder_right;
        raw.gyro = sf->gyro;
        raw.accel_x = sf->accel_x;
        raw.accel_z = sf->accel_z;
        wfw_controller_step(&s->controller, &raw, &o);
        /* SPEC: motors stay at 0 V while the gyro bias is being estimated. */
        mv = o.calibrating ? 0
                           : (int_least16_t)to_units(o.voltage, WFW_VOLT_Q, 1000, -32767 - 1,
                                                     32767);
        a->motor_left_mv = mv;
        a->motor_right_mv = mv;
        a->fd_hat_mn = (int_least32_t)to_units(o.fd_hat, WFW_FORCE_Q, 1000, WQ_INT32_MIN,
                                               WQ_INT32_MAX);
        a->theta_hat_urad = (int_least32_t)to_units(o.x[2], WFW_THETA_Q, 1000000L,
                                                    WQ_INT32_MIN, WQ_INT32_MAX);
        a->phi_ref_urad = (int_least32_t)to_units(o.phi_ref, WFW_PHI_Q, 1000000L, WQ_INT32_MIN,
                                                  WQ_INT32_MAX);
        status |= WP_STATUS_RUNNING;
        if (o.saturated && !o.calibrating) {
            status |= WP_STATUS_SATURATED;
        }
        if (o.calibrating) {
            status |= WP_STATUS_BIAS_CALIBRATING;
        }
        if (o.hfmc_active) {
            status |= WP_STATUS_HFMC_ACTIVE;
        }
    } else if (s->state == WFW_SAFE) {
        status |= WP_STATUS_SAFE_STATE;
    }
    a->status = status;
    send(s, now_us, out, WP_MSG_ACTUATOR_FRAME, seq, &m);
}

void wfw_session_on_frame(wfw_session *s, const wp_frame *f, uint64_t now_us, wfw_outbox *out)
{
    uint_least32_t seq = f->seq;
    wp_message reply;
    unsigned int type;
    if (f->msg_type & WP_MSG_DIR_DUT_TO_RIG) {
        /* A DUT-to-rig message arriving here is a wiring loop or a confused peer. */
        fault(s, now_us, out, WP_FAULT_PROTOCOL, f->msg_type);
        return;
    }
    s->last_rx_us = now_us;
    if (s->have_last_rig_seq && seq != ((s->last_rig_seq + 1u) & 0xFFFFFFFFUL)) {
        s->seq_gap = 1;
    }
    s->have_last_rig_seq = 1;
    s->last_rig_seq = seq;
    switch (f->msg_type) {
    case WP_MSG_HELLO:
        on_hello(s, &f->msg.hello, seq, now_us, out);
        break;
    case WP_MSG_CONFIGURE:
        type = on_configure(s, &f->msg.configure, &reply);
        send(s, now_us, out, type, seq, &reply);
        break;
    case WP_MSG_COMMAND:
        on_command(s, &f->msg.command, now_us);
        break;
    case WP_MSG_SENSOR_FRAME:
        on_sensors(s, &f->msg.sensor_frame, seq, now_us, out);
        break;
    default: /* RigHeartbeat: liveness only (last_rx_us); never feeds the watchdog. */
        break;
    }
}

void wfw_session_poll(wfw_session *s, uint64_t now_us, wfw_outbox *out)
{
    uint64_t since_sensor = sat_sub(now_us, s->last_sensor_us);
    if (s->state == WFW_RUNNING && since_sensor >= s->watchdog_us) {
        uint64_t ms = since_sensor / 1000u;
        s->state = WFW_SAFE;
        fault(s, now_us, out, WP_FAULT_SENSOR_TIMEOUT,
              (uint_least32_t)(ms > 0xFFFFFFFFu ? 0xFFFFFFFFu : ms));
    }
    if ((s->state == WFW_IDLE || s->state == WFW_SAFE) &&
        sat_sub(now_us, s->last_rx_us) >= (uint64_t)WP_LINK_TIMEOUT_MS * 1000u) {
        s->state = WFW_UNLINKED;
    }
    if (s->state != WFW_UNLINKED &&
        sat_sub(now_us, s->last_tx_us) >= (uint64_t)WP_HEARTBEAT_INTERVAL_MS * 1000u) {
        wp_message m;
        uint_least16_t status = 0;
        if (s->state == WFW_SAFE) {
            status |= WP_STATUS_SAFE_STATE;
        }
        if (s->state == WFW_RUNNING) {
            status |= WP_STATUS_RUNNING;
        }
        if (s->fault_latched) {
            status |= WP_STATUS_FAULT_LATCHED;
        }
        if (s->settings.hfmc_enabled) {
            status |= WP_STATUS_HFMC_ENABLED;
        }
        m.dut_heartbeat.uptime_ms = (uint_least32_t)((now_us / 1000u) & 0xFFFFFFFFu);
        m.dut_heartbeat.status = status;
        send(s, now_us, out, WP_MSG_DUT_HEARTBEAT, s->have_last_rig_seq ? s->last_rig_seq : 0u,
             &m);
    }
}
