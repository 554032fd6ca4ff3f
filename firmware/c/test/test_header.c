/*
 * Design-header check of the C firmware, for ANY design header (built with
 * -DWFW_GAINS_HEADER='"path"'; `make check-design-header`, `make check-other-params`, and the
 * Rust test firmware/tests/suite/c_header.rs, which builds it against headers designed for other
 * parameter sets).
 *
 * It checks, with integers only like the core, that the firmware built against the header runs
 * that header's design:
 *   - the observer coefficients the core computes from the header's unit-pole basis at the
 *     header's pole and rate equal the header's own WIPRIG_OBS_L / G_Y / A_Z / G_U (which the
 *     Rust design tools computed from the continuous model, not from the basis);
 *   - the session defaults and the controller configuration decode the header's settings
 *     (HFMC defaults, observer choice and pole, r, bias samples, filter constants, K_D, V_max);
 * and prints, one per line, every coefficient the core computed as "NAME m q" (value = m / 2^q)
 * or "NAME value", for the Rust test to compare with the design's floats:
 *   coef CHOICE {l0..l3,g_y0..g_y3,g_u,k_z} m q   for the three choices at the header's pole
 *   cfg {k0..k3,wheel_r,comp_1ma,rate_b,axle_c} m q, cfg v_max_q24 V, cfg bias_samples N
 *   default {hfmc_enabled,h_urad_per_ns,dead_zone_lower_mn,dead_zone_upper_mn,observer,
 *            observer_pole_mrad_s} V
 * Exit 1 if a check fails.
 */
#include <stdio.h>

#include "wfw_controller.h"
#include "wfw_q.h"
#include "wfw_session.h"
#include WFW_GAINS_HEADER

static int failures = 0;

static int64_t coef_q(wq_coef c, int q)
{
    return q_shr_round(c.m, (int)c.q - q);
}

/* |got - want| <= 64 LSB + 2^-24 |want| (the core's coefficients have 29-30 bits). */
static void near(const char *what, int i, int64_t got, int64_t want)
{
    int64_t d = got - want;
    int64_t tol = 64 + (want < 0 ? -want : want) / 16777216;
    if (d > tol || -d > tol) {
        failures++;
        fprintf(stderr, "test_header: %s[%d] = %lld, header %lld (tolerance %lld)\n", what, i,
                (long long)got, (long long)want, (long long)tol);
    }
}

static void expect(const char *what, long long got, long long want)
{
    if (got != want) {
        failures++;
        fprintf(stderr, "test_header: %s = %lld, header %lld\n", what, got, want);
    }
}

static void print_coef(const char *prefix, const char *name, wq_coef c)
{
    printf("%s %s %ld %d\n", prefix, name, (long)c.m, (int)c.q);
}

int main(void)
{
    static const char *const choices[3] = {"moment", "min-norm", "wheel-row"};
    static const int32_t l[4] = WIPRIG_OBS_L_Q;
    static const int32_t gy[4] = WIPRIG_OBS_G_Y_Q;
    static const int32_t kd[4] = WIPRIG_K_D_Q;
    static wfw_controller c;
    wfw_settings d;
    wfw_params p;
    wfw_observer_coefs o;
    char name[16];
    int ch, i;
    const uint_least32_t rate = (uint_least32_t)WIPRIG_DESIGN_RATE_HZ;

    /* Session defaults: everything from the header. */
    wfw_default_settings(&d);
    expect("default observer", d.observer, WIPRIG_DESIGN_OBSERVER_CHOICE);
    expect("default hfmc_enabled", d.hfmc_enabled, WIPRIG_HFMC_ENABLED != 0);
    expect("default h_urad_per_ns", d.h_urad_per_ns,
           q_shr_round((int64_t)WIPRIG_HFMC_H_Q * 1000000, WIPRIG_HFMC_H_QBITS));
    expect("default dead_zone_lower_mn", (long long)d.dead_zone_lower_mn,
           q_shr_round((int64_t)WIPRIG_HFMC_DEAD_ZONE_LOWER_Q * 1000,
                       WIPRIG_HFMC_DEAD_ZONE_LOWER_QBITS));
    expect("default dead_zone_upper_mn", (long long)d.dead_zone_upper_mn,
           q_shr_round((int64_t)WIPRIG_HFMC_DEAD_ZONE_UPPER_Q * 1000,
                       WIPRIG_HFMC_DEAD_ZONE_UPPER_QBITS));
    printf("default hfmc_enabled %d\n", d.hfmc_enabled);
    printf("default h_urad_per_ns %ld\n", (long)d.h_urad_per_ns);
    printf("default dead_zone_lower_mn %lu\n", (unsigned long)d.dead_zone_lower_mn);
    printf("default dead_zone_upper_mn %lu\n", (unsigned long)d.dead_zone_upper_mn);
    printf("default observer %d\n", d.observer);
    printf("default observer_pole_mrad_s %ld\n", (long)d.observer_pole_mrad_s);

    /* The basis at the design pole and rate gives the design's own discrete coefficients. */
    wfw_observer_coefficients(WIPRIG_DESIGN_OBSERVER_CHOICE, d.observer_pole_mrad_s, rate, &o);
    for (i = 0; i < 4; i++) {
        near("OBS_L", i, coef_q(o.l[i], WIPRIG_OBS_L_QBITS), l[i]);
        near("OBS_G_Y", i, coef_q(o.g_y[i], WIPRIG_OBS_G_Y_QBITS), gy[i]);
    }
    near("1 - OBS_A_Z", 0, coef_q(o.k_z, WIPRIG_OBS_A_Z_QBITS),
         q_pow2(WIPRIG_OBS_A_Z_QBITS) - WIPRIG_OBS_A_Z_Q);
    near("OBS_G_U", 0, coef_q(o.g_u, WIPRIG_OBS_G_U_QBITS), WIPRIG_OBS_G_U_Q);

    for (ch = 0; ch < 3; ch++) {
        char prefix[24];
        wfw_observer_coefficients(ch, d.observer_pole_mrad_s, rate, &o);
        snprintf(prefix, sizeof prefix, "coef %s", choices[ch]);
        for (i = 0; i < 4; i++) {
            snprintf(name, sizeof name, "l%d", i);
            print_coef(prefix, name, o.l[i]);
        }
        for (i = 0; i < 4; i++) {
            snprintf(name, sizeof name, "g_y%d", i);
            print_coef(prefix, name, o.g_y[i]);
        }
        print_coef(prefix, "g_u", o.g_u);
        print_coef(prefix, "k_z", o.k_z);
    }

    /* The controller configuration (Hello scales of the rig's emulated sensors). */
    p.rate_hz = rate;
    p.encoder_counts_per_rev = 57344;
    p.gyro_nrad_s_per_lsb = 133231;
    p.accel_nm_s2_per_lsb = 10000000;
    p.hfmc_enabled = d.hfmc_enabled;
    p.h_urad_per_ns = d.h_urad_per_ns;
    p.dead_zone_lower_mn = d.dead_zone_lower_mn;
    p.dead_zone_upper_mn = d.dead_zone_upper_mn;
    p.observer = d.observer;
    p.observer_pole_mrad_s = d.observer_pole_mrad_s;
    wfw_controller_configure(&c, &p);
    for (i = 0; i < 4; i++) {
        near("K_D", i, coef_q(c.cfg.k[i], WIPRIG_K_D_QBITS), kd[i]);
        snprintf(name, sizeof name, "k%d", i);
        print_coef("cfg", name, c.cfg.k[i]);
    }
    near("WHEEL_RADIUS", 0, coef_q(c.cfg.wheel_r, WIPRIG_WHEEL_RADIUS_QBITS), WIPRIG_WHEEL_RADIUS_Q);
    expect("bias_samples", (long long)c.cfg.bias_samples, WIPRIG_BIAS_CALIBRATION_SAMPLES);
    print_coef("cfg", "wheel_r", c.cfg.wheel_r);
    print_coef("cfg", "comp_1ma", c.cfg.comp_1ma);
    print_coef("cfg", "rate_b", c.cfg.rate_b);
    print_coef("cfg", "axle_c", c.cfg.axle_c);
    print_coef("cfg", "h_dt", c.cfg.h_dt);
    printf("cfg v_max_q24 %ld\n", (long)c.cfg.v_max);
    printf("cfg bias_samples %lu\n", (unsigned long)c.cfg.bias_samples);

    if (failures) {
        fprintf(stderr, "test_header: %d check(s) failed against %s\n", failures, WFW_GAINS_HEADER);
        return 1;
    }
    fprintf(stderr, "test_header: the core built against %s runs its design\n", WFW_GAINS_HEADER);
    return 0;
}
