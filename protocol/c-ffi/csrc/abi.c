/*
 * Test-only ABI description of the C library's structs on this host, so the
 * Rust mirrors in src/lib.rs can be checked field by field (sizeof and
 * offsetof here describe the host's in-memory layout for FFI; the library
 * itself never uses sizeof for wire sizes).
 */
#include <stddef.h>

#include "wiprig_proto.h"

typedef struct {
    const char *name;
    size_t value;
} wp_abi_entry;

#define SIZE(T) {#T, sizeof(T)}
#define OFF(T, f) {#T "." #f, offsetof(T, f)}

static const wp_abi_entry ENTRIES[] = {
    SIZE(wp_octet),
    SIZE(wp_counter),
    SIZE(wp_hello),
    OFF(wp_hello, protocol_version),
    OFF(wp_hello, sample_rate_hz),
    OFF(wp_hello, encoder_counts_per_rev),
    OFF(wp_hello, gyro_nrad_s_per_lsb),
    OFF(wp_hello, accel_nm_s2_per_lsb),
    SIZE(wp_configure),
    OFF(wp_configure, field_mask),
    OFF(wp_configure, hfmc_enabled),
    OFF(wp_configure, observer),
    OFF(wp_configure, h_gain_urad_per_ns),
    OFF(wp_configure, dead_zone_lower_mn),
    OFF(wp_configure, dead_zone_upper_mn),
    OFF(wp_configure, observer_pole_mrad_s),
    SIZE(wp_command),
    OFF(wp_command, kind),
    OFF(wp_command, watchdog_ms),
    SIZE(wp_sensor_frame),
    OFF(wp_sensor_frame, encoder_left),
    OFF(wp_sensor_frame, encoder_right),
    OFF(wp_sensor_frame, gyro),
    OFF(wp_sensor_frame, accel_x),
    OFF(wp_sensor_frame, accel_z),
    OFF(wp_sensor_frame, rig_tick_us),
    SIZE(wp_rig_heartbeat),
    OFF(wp_rig_heartbeat, uptime_ms),
    SIZE(wp_hello_ack),
    OFF(wp_hello_ack, protocol_version),
    OFF(wp_hello_ack, status),
    OFF(wp_hello_ack, firmware_name),
    OFF(wp_hello_ack, firmware_major),
    OFF(wp_hello_ack, firmware_minor),
    OFF(wp_hello_ack, firmware_patch),
    OFF(wp_hello_ack, capabilities),
    SIZE(wp_configure_ack),
    OFF(wp_configure_ack, applied_mask),
    SIZE(wp_configure_refused),
    OFF(wp_configure_refused, reason),
    OFF(wp_configure_refused, field),
    SIZE(wp_actuator_frame),
    OFF(wp_actuator_frame, motor_left_mv),
    OFF(wp_actuator_frame, motor_right_mv),
    OFF(wp_actuator_frame, fd_hat_mn),
    OFF(wp_actuator_frame, theta_hat_urad),
    OFF(wp_actuator_frame, phi_ref_urad),
    OFF(wp_actuator_frame, status),
    SIZE(wp_fault),
    OFF(wp_fault, code),
    OFF(wp_fault, detail),
    SIZE(wp_dut_heartbeat),
    OFF(wp_dut_heartbeat, uptime_ms),
    OFF(wp_dut_heartbeat, status),
    SIZE(wp_message),
    SIZE(wp_frame),
    OFF(wp_frame, version),
    OFF(wp_frame, msg_type),
    OFF(wp_frame, seq),
    OFF(wp_frame, msg),
    SIZE(wp_decoder_stats),
    OFF(wp_decoder_stats, bytes),
    OFF(wp_decoder_stats, frames),
    OFF(wp_decoder_stats, empty),
    OFF(wp_decoder_stats, oversize),
    OFF(wp_decoder_stats, cobs_errors),
    OFF(wp_decoder_stats, runts),
    OFF(wp_decoder_stats, crc_errors),
    OFF(wp_decoder_stats, version_mismatch),
    OFF(wp_decoder_stats, unknown_type),
    OFF(wp_decoder_stats, bad_length),
    SIZE(wp_decoder),
    OFF(wp_decoder, buf),
    OFF(wp_decoder, len),
    OFF(wp_decoder, overflow),
    OFF(wp_decoder, stats),
};

size_t wp_abi_count(void);
const char *wp_abi_name(size_t i);
size_t wp_abi_value(size_t i);

size_t wp_abi_count(void)
{
    return sizeof ENTRIES / sizeof ENTRIES[0];
}

const char *wp_abi_name(size_t i)
{
    return i < wp_abi_count() ? ENTRIES[i].name : NULL;
}

size_t wp_abi_value(size_t i)
{
    return i < wp_abi_count() ? ENTRIES[i].value : 0;
}
