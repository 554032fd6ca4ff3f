/*
 * wfw_session.h: the DUT side of a protocol session (protocol/SPEC.md sections 10-12), the
 * C twin of firmware/src/session.rs: handshake, Configure (all or nothing), Start / Stop /
 * Reset, SensorFrame -> ActuatorFrame with telemetry, the sensor watchdog and the safe state,
 * the link timeout, heartbeats.
 *
 * No clock and no I/O: every call gets the time in microseconds (a CPU timer on the DSP, the
 * monotonic clock on a host) and appends its replies, encoded, to an outbox the caller drains
 * to the UART. No malloc; the whole session is one caller-owned object.
 */
#ifndef WFW_SESSION_H
#define WFW_SESSION_H

#include <stddef.h>
#include <stdint.h>
#include "wiprig_proto.h"
#include "wfw_controller.h"

#ifdef __cplusplus
extern "C" {
#endif

/** The name this build reports in HelloAck, and its version. */
#define WFW_FIRMWARE_NAME "wiprig-fw-c"
#define WFW_FIRMWARE_MAJOR 0u
#define WFW_FIRMWARE_MINOR 1u
#define WFW_FIRMWARE_PATCH 0u

/** Session states (SPEC.md 10.3). */
enum { WFW_UNLINKED = 0, WFW_IDLE = 1, WFW_RUNNING = 2, WFW_SAFE = 3 };

/** Bounds on what Configure may set (session.rs): outside them the DUT refuses. */
#define WFW_MAX_ABS_H_URAD_PER_NS 10000000L /* |H| <= 10 rad/(N s) */
#define WFW_MAX_POLE_MRAD_S 2000000L        /* p <= 2000 /s */
#define WFW_MAX_RATE_HZ 20000uL

/** Encoded replies waiting for the UART (room for 8 of the largest frames). */
#define WFW_OUTBOX_CAP (8u * WP_MAX_FRAME_LEN)
typedef struct {
    wp_octet buf[WFW_OUTBOX_CAP];
    size_t len;
    uint_least32_t frames;
    uint_least32_t dropped; /* frames that did not fit (the caller drains too rarely) */
} wfw_outbox;

/** The settings Configure may change; Reset restores the defaults. */
typedef struct {
    int hfmc_enabled;
    int_least32_t h_urad_per_ns;
    uint_least32_t dead_zone_lower_mn;
    uint_least32_t dead_zone_upper_mn;
    int observer;
    int_least32_t observer_pole_mrad_s; /* magnitude p > 0 */
} wfw_settings;

typedef struct {
    wfw_settings defaults;
    wfw_settings settings;
    int state;
    int have_controller;
    wfw_controller controller;
    /* From the accepted Hello. */
    uint_least32_t rate_hz;
    uint_least32_t encoder_counts_per_rev;
    uint_least32_t gyro_nrad_s_per_lsb;
    uint_least32_t accel_nm_s2_per_lsb;
    uint64_t watchdog_us;
    int have_last_rig_seq;
    uint_least32_t last_rig_seq;
    int seq_gap;
    int fault_latched;
    uint64_t last_rx_us;
    uint64_t last_tx_us;
    uint64_t last_sensor_us;
    int have_unlinked_fault;
    uint64_t last_unlinked_fault_us;
} wfw_session;

/** The firmware defaults, all from the design header: observer choice and pole, HFMC on/off, H
 * and the dead zone (reference: moment, 20 /s, on, H = -0.4, 5-15 N). */
void wfw_default_settings(wfw_settings *s);
/** A session in Unlinked with the given defaults. */
void wfw_session_init(wfw_session *s, const wfw_settings *defaults);
/** Capabilities announced in HelloAck (SPEC.md 9.2). */
uint_least32_t wfw_capabilities(void);
/** Handles one decoded frame received at now_us. */
void wfw_session_on_frame(wfw_session *s, const wp_frame *f, uint64_t now_us, wfw_outbox *out);
/** Housekeeping: sensor watchdog, link timeout, heartbeats (call at least every millisecond). */
void wfw_session_poll(wfw_session *s, uint64_t now_us, wfw_outbox *out);

void wfw_outbox_clear(wfw_outbox *o);

#ifdef __cplusplus
}
#endif

#endif /* WFW_SESSION_H */
