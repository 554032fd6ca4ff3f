/*
 * wfw_controller.h: the balancing controller in fixed point, step for step the Rust
 * firmware's firmware/src/controller/{mod,sensing,observer,hfmc}.rs.
 *
 * Order within a sample k (as in controller/mod.rs):
 *   1. sensing: raw counts -> x_hat[k] = [phi, phi', theta, theta'];
 *   2. observer: F_hat[k] = z[k] + L x_hat[k];
 *   3. HFMC: phi_ref[k] = phi_ref[k-1] + H deadzone(F_hat[k]) T;
 *   4. LQR: u[k] = sat(-K_d (x_hat[k] - [phi_ref[k], 0, 0, 0]));
 *   5. observer advance with the *applied* (saturated) u[k].
 *
 * Signal formats (int32_t, value = integer / 2^Q), with their range and resolution:
 *   phi, phi_ref      Q20   +-2048 rad        9.5e-7 rad  (encoder step: 1.1e-4 rad)
 *   theta             Q24   +-128 rad         6.0e-8 rad
 *   phi', theta'      Q24   +-128 rad/s       6.0e-8 rad/s
 *   phi''             Q16   +-32768 rad/s^2   1.5e-5 rad/s^2
 *   accelerations     Q20   +-2048 m/s^2      9.5e-7 m/s^2
 *   F_hat, z          Q16   +-32768 N         1.5e-5 N
 *   voltage           Q24   +-128 V           6.0e-8 V
 * The filter states with small update gains (theta, phi'', z) and the HFMC integral are
 * int64_t with 16 or more extra fraction bits, so a small gain times a small error never
 * rounds to zero (a first-order fixed-point filter otherwise stalls short of its input: the
 * classic dead band); their outputs are rounded to the formats above. Coefficients
 * are wq_coef (wfw_q.h), built by wfw_controller_configure() from integers only.
 * No malloc, no floating point: everything is in the caller's wfw_controller object.
 */
#ifndef WFW_CONTROLLER_H
#define WFW_CONTROLLER_H

#include <stdint.h>
#include "wfw_q.h"

#ifdef __cplusplus
extern "C" {
#endif

#define WFW_PHI_Q 20
#define WFW_THETA_Q 24
#define WFW_RATE_Q 24
#define WFW_PHIDDOT_Q 16
#define WFW_ACCEL_Q 20
#define WFW_FORCE_Q 16
#define WFW_VOLT_Q 24
#define WFW_PHIREF_ACC_Q 40
#define WFW_THETA_ACC_Q 40
#define WFW_PHIDDOT_ACC_Q 32
#define WFW_Z_Q 32

/*
 * Everything design-dependent (the gains, the observer bases of all three choices, the wheel
 * radius, the filter time constants, the gyro-bias sample count, the encoder signs and the HFMC
 * defaults) comes from the design header (`wiprig design --emit c-header`, WFW_GAINS_HEADER),
 * as reference::firmware_spec gives them to the Rust firmware; see wfw_controller.c.
 */

/* Observer choices (ObserverChoice::index; the wire's ObserverKind codes are the same). */
#define WFW_OBSERVER_MOMENT 0
#define WFW_OBSERVER_MIN_NORM 1
#define WFW_OBSERVER_WHEEL_ROW 2

/** What a configuration is built from: the rig's Hello and the session's settings. */
typedef struct {
    uint_least32_t rate_hz;
    uint_least32_t encoder_counts_per_rev;
    uint_least32_t gyro_nrad_s_per_lsb;
    uint_least32_t accel_nm_s2_per_lsb;
    int hfmc_enabled;
    int_least32_t h_urad_per_ns;         /* H, urad per N s (<= 0) */
    uint_least32_t dead_zone_lower_mn;
    uint_least32_t dead_zone_upper_mn;
    int observer;                        /* WFW_OBSERVER_* */
    int_least32_t observer_pole_mrad_s;  /* p > 0, mrad/s (the magnitude of the pole) */
} wfw_params;

/** Observer coefficients (ObserverCoefficients): z[k+1] = z - k_z z + g_y.y + g_u u. */
typedef struct {
    wq_coef l[4];
    wq_coef g_y[4];
    wq_coef g_u;
    wq_coef k_z; /* 1 - a_z = 1 - exp(-p T) */
} wfw_observer_coefs;

/** Every coefficient of the control path. */
typedef struct {
    uint_least32_t rate_hz;
    wq_coef k[4];        /* discrete LQR gain (design header) */
    int32_t v_max;       /* Q24 */
    /* sensing */
    wq_coef gyro_scale;  /* rad/s per LSB */
    wq_coef accel_scale; /* m/s^2 per LSB */
    wq_coef rel_per_count2;  /* rad per count, / 2 (mean of two counters) */
    wq_coef rate_per_count2; /* rad/s per count per sample, / 2 */
    wq_coef dt;          /* T (s) */
    wq_coef comp_1ma;    /* 1 - a = T / (tau + T) */
    wq_coef rate_b;      /* T / (tau_rate + T) */
    wq_coef axle_c;      /* T / (tau_axle + T) */
    wq_coef wheel_r;     /* m */
    uint_least32_t bias_samples;
    wfw_observer_coefs obs;
    /* HFMC */
    int hfmc_enabled;
    wq_coef h_dt;        /* H T, rad per N per sample */
    int32_t dz_lower;    /* Q16 */
    int32_t dz_upper;    /* Q16 */
    wq_coef dz_ramp;     /* upper / (upper - lower) */
} wfw_config;

/** Raw readings of one sample (RawSample). */
typedef struct {
    int_least32_t encoder_left;
    int_least32_t encoder_right;
    int_least16_t gyro;
    int_least16_t accel_x;
    int_least16_t accel_z;
} wfw_raw;

/** Filter states (Sensing, Observer, Hfmc). */
typedef struct {
    int started;
    int_least32_t last_counts[2];
    int64_t counts[2];
    int32_t rel_rate;   /* Q24 */
    int64_t theta;      /* Q40: the extra bits keep the 1/(tau rate) = 1/2001 update from
                         * stalling (in Q24 it would stop within +-1000 LSB = 6e-5 rad) */
    int64_t bias_sum;   /* Q24 */
    uint_least32_t bias_n;
    int32_t bias;       /* Q24 */
    int32_t phi_dot;    /* Q24 */
    int64_t phi_ddot;   /* Q32 (same reason: the update gain is 1/51) */
    int obs_started;
    int64_t z;          /* Q32 (the decay 1 - a_z = 0.0198 would stall a Q16 state) */
    int64_t phi_ref;    /* Q40 */
} wfw_state;

/** What one sample produced (ControlOutput, without td_hat, which is not on the wire). */
typedef struct {
    int32_t voltage;    /* Q24, saturated */
    int saturated;
    int32_t fd_hat;     /* Q16 */
    int32_t x[4];       /* phi Q20, phi' Q24, theta Q24, theta' Q24 */
    int32_t phi_ref;    /* Q20 */
    int calibrating;
    int hfmc_active;
} wfw_output;

typedef struct {
    wfw_config cfg;
    wfw_state st;
} wfw_controller;

/** The unit-pole observer coefficients for choice, pole p (mrad/s) and rate (basis form). */
void wfw_observer_coefficients(int choice, int_least32_t pole_mrad_s, uint_least32_t rate_hz,
                               wfw_observer_coefs *out);
/** Builds the configuration from p (gains from the design header) and resets the states. */
void wfw_controller_configure(wfw_controller *c, const wfw_params *p);
/** Filters, observer, reference and bias estimate back to power-up. */
void wfw_controller_reset(wfw_controller *c);
/** One sample. */
void wfw_controller_step(wfw_controller *c, const wfw_raw *raw, wfw_output *out);
/** The soft dead zone on Q16 forces (hfmc::dead_zone). */
int32_t wfw_dead_zone(int32_t f, int32_t lower, int32_t upper, wq_coef ramp);

#ifdef __cplusplus
}
#endif

#endif /* WFW_CONTROLLER_H */
