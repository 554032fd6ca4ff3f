/*
 * Unit tests of the C firmware core (host). Integers only, like the core: expected values are
 * closed forms, figures computed independently in Python (tools/check_design_header.py's
 * linearization, and the numbers quoted below with the expression that produced them), the
 * design header's own
 * coefficients, and the Rust firmware's replies to a recorded sensor stream (test/ref_rust.h,
 * from tools/diff_vs_rust.py). Frames are built and parsed with the protocol library.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wfw_controller.h"
#include "wfw_q.h"
#include "wfw_hal.h"
#include "wfw_loop.h"
#include "wfw_session.h"
#include "wiprig_proto.h"
#include WFW_GAINS_HEADER
#include "ref_rust.h"

static int failures = 0;
static int checks = 0;

#define CHECK(cond)                                                                           \
    do {                                                                                      \
        checks++;                                                                             \
        if (!(cond)) {                                                                        \
            failures++;                                                                       \
            fprintf(stderr, "%s:%d: check failed: %s\n", __FILE__, __LINE__, #cond);          \
        }                                                                                     \
    } while (0)

#define CHECK_NEAR(got, want, tol)                                                            \
    do {                                                                                      \
        long long g_ = (long long)(got), w_ = (long long)(want), t_ = (long long)(tol);       \
        checks++;                                                                             \
        if (g_ - w_ > t_ || w_ - g_ > t_) {                                                   \
            failures++;                                                                       \
            fprintf(stderr, "%s:%d: %s = %lld, want %lld +- %lld\n", __FILE__, __LINE__,      \
                    #got, g_, w_, t_);                                                        \
        }                                                                                     \
    } while (0)

/* A coefficient's value in Q q as int64 (for comparisons). */
static int64_t coef_q(wq_coef c, int q)
{
    return q_shr_round(c.m, (int)c.q - q);
}

/* ---- Q arithmetic against closed forms ---------------------------------------------------- */

static void test_q_arithmetic(void)
{
    int i;
    CHECK(q_mul(3 * 1048576, 5 * 1048576, 20) == 15 * 1048576);
    CHECK(q_mul(1, 1, 1) == 1);   /* 0.5 rounds up */
    CHECK(q_mul(-1, 1, 1) == 0);  /* -0.5 rounds toward +inf */
    CHECK(q_mul(-3, 1, 1) == -1); /* -1.5 -> -1 */
    CHECK(q_mul(INT32_MAX, INT32_MAX, 0) == INT32_MAX);
    CHECK(q_mul(INT32_MIN, INT32_MAX, 0) == INT32_MIN);
    CHECK(q_add(INT32_MAX, 1) == INT32_MAX);
    CHECK(q_sub(INT32_MIN, 1) == INT32_MIN);
    CHECK(q_abs(INT32_MIN) == INT32_MAX);
    CHECK(q_asr(-5, 1) == -3);
    CHECK(q_asr(-4, 2) == -1);
    CHECK(q_asr(5, 1) == 2);
    CHECK(q_shr_round(-6, 2) == -1); /* -1.5 -> -1 */
    CHECK(q_shr_round(3, -4) == 48);
    CHECK(q_conv(1 << 24, 24, 20) == 1 << 20);
    /* ratios: m / 2^q within one LSB of num / den */
    {
        static const int64_t nd[][2] = {{1, 3}, {-22, 7}, {1, 1000000}, {1000000, 2000001},
                                        {400000, 1000000000LL}, {1000000000000LL, 3}, {7, -9}};
        for (i = 0; i < (int)(sizeof nd / sizeof nd[0]); i++) {
            wq_coef c = wq_ratio(nd[i][0], nd[i][1]);
            int64_t num = nd[i][0], den = nd[i][1];
            /* |m den - num 2^q| <= |den| (error <= 1 LSB) */
            CHECK(c.m < (1L << 30) && c.m > -(1L << 30));
            if (c.q >= 0 && c.q < 40) {
                int64_t lhs = (int64_t)c.m * den - num * q_pow2(c.q);
                int64_t lim = den < 0 ? -den : den;
                CHECK(lhs <= lim && lhs >= -lim);
            }
            CHECK(c.m == 0 || (c.m >= (1L << 29) || c.m <= -(1L << 29)) || c.q == 0);
        }
    }
    /* 1 - exp(-x): x in Q40, expected in Q50 = round(-expm1(-x) 2^50) (Python math.expm1) */
    {
        static const int64_t e[][2] = {
            {1099511628LL, 1125337144492LL},      /* x = 0.001 */
            {21990232556LL, 22294311879285LL},    /* x = 0.02 */
            {54975581389LL, 54910786411307LL},    /* x = 0.05 */
            {2199023255552LL, 973525924054002LL}, /* x = 2.0 */
            {329853488333LL, 291812741189759LL},  /* x = 0.3 */
        };
        for (i = 0; i < 5; i++) {
            wq_coef k = wq_one_minus_exp_neg(wq_from_q(e[i][0], 40));
            /* x itself is rounded to Q40 (<= 5e-13 abs) and k has ~30 bits: 2e-9 relative */
            CHECK_NEAR(coef_q(k, 50), e[i][1], e[i][1] / 400000000 + 2048);
        }
        CHECK(coef_q(wq_one_minus_exp_neg(wq_from_q(0, 40)), 30) == 0);
        CHECK(coef_q(wq_one_minus_exp_neg(wq_from_q(100, 0)), 30) == (1L << 30));
    }
    /* CORDIC sin/cos: {theta Q24, round(sin 2^30), round(cos 2^30)} of the Q24 angle */
    {
        static const int32_t sc[][3] = {
            {0L, 0L, 1073741824L},          {1677722L, 107195340L, 1068377585L},
            {-8388608L, -514779252L, 942297101L}, {20132659L, 1000769344L, 389078688L},
            {41943040L, 642604572L, -860221407L}, {-50331648L, -151526455L, -1062996349L},
            {52707134L, 2850L, -1073741824L}, {117440512L, 705433989L, 809496382L},
        };
        for (i = 0; i < 8; i++) {
            int32_t s, c;
            wq_sincos(sc[i][0], &s, &c);
            CHECK_NEAR(s, sc[i][1], 16);
            CHECK_NEAR(c, sc[i][2], 16);
        }
    }
    /* CORDIC atan2: {y, x, round(atan2(y, x) 2^24)} */
    {
        static const int32_t at[][3] = {
            {0L, 1048576L, 0L},          {1048576L, 1048576L, 13176795L},
            {-1048576L, 1048576L, -13176795L}, {1048576L, -1048576L, 39530384L},
            {-1048576L, -1048576L, -39530384L}, {0L, -1048576L, 52707179L},
            {3145728L, -1049L, 26359184L}, {-2097152L, 524288L, -22243529L},
            {514327L, 10286531L, 838164L}, {-105L, 10276045L, -171L},
        };
        for (i = 0; i < 10; i++) {
            CHECK_NEAR(wq_atan2(at[i][0], at[i][1]), at[i][2], 2);
        }
        CHECK(wq_atan2(0, 0) == 0);
    }
}

/* ---- observer coefficients, dead zone, LQR ------------------------------------------------ */

static void test_observer_coefficients(void)
{
    static const int32_t l[4] = WIPRIG_OBS_L_Q;
    static const int32_t gy[4] = WIPRIG_OBS_G_Y_Q;
    wfw_observer_coefs c;
    int i;
    /* The unit-pole basis at the design pole and rate must give the design header's
     * coefficients (computed by the Rust design tools from the continuous model). */
    wfw_observer_coefficients(WIPRIG_DESIGN_OBSERVER_CHOICE, 20000, (uint_least32_t)WIPRIG_DESIGN_RATE_HZ,
                              &c);
    for (i = 0; i < 4; i++) {
        CHECK_NEAR(coef_q(c.l[i], WIPRIG_OBS_L_QBITS), l[i], 64);      /* 1.5e-5 N per unit */
        CHECK_NEAR(coef_q(c.g_y[i], WIPRIG_OBS_G_Y_QBITS), gy[i], 64); /* 2.4e-7 */
    }
    CHECK_NEAR(coef_q(c.k_z, WIPRIG_OBS_A_Z_QBITS), (1L << WIPRIG_OBS_A_Z_QBITS) - WIPRIG_OBS_A_Z_Q, 4);
    CHECK_NEAR(coef_q(c.g_u, WIPRIG_OBS_G_U_QBITS), WIPRIG_OBS_G_U_Q, 4);
    /* The other two choices at p = 20, 1 kHz, for the reference parameters (the checked-in
     * header): L, g_y, g_u = -(1 - e^-pT) L1 B from the independent linearization of
     * tools/check_design_header.py (Q28; L in Q22). Any header: test/test_header.c. */
    wfw_observer_coefficients(WFW_OBSERVER_MIN_NORM, 20000, 1000, &c);
    CHECK_NEAR(coef_q(c.l[3], 22), -572331112L, 64);
    CHECK_NEAR(coef_q(c.g_y[1], 28), 400117374L, 64);
    CHECK_NEAR(coef_q(c.g_y[3], 28), 341261642L, 64);
    CHECK_NEAR(coef_q(c.g_u, 28), -386363117L, 64);
    wfw_observer_coefficients(WFW_OBSERVER_WHEEL_ROW, 20000, 1000, &c);
    CHECK_NEAR(coef_q(c.l[1], 22), -502477619L, 64);
    CHECK_NEAR(coef_q(c.g_y[1], 28), -53593186L, 64);
    CHECK_NEAR(coef_q(c.g_y[3], 28), 1401927446L, 64);
    CHECK_NEAR(coef_q(c.g_u, 28), 694542746L, 64);
}

#define N_Q16(n) ((int32_t)((n) * 65536L))

static void test_dead_zone(void)
{
    wq_coef ramp = wq_ratio(15000, 10000); /* upper / (upper - lower) for 5..15 N */
    int32_t lo = N_Q16(5), hi = N_Q16(15);
    CHECK(wfw_dead_zone(N_Q16(4), lo, hi, ramp) == 0);
    CHECK(wfw_dead_zone(N_Q16(5), lo, hi, ramp) == 0);
    CHECK(wfw_dead_zone(N_Q16(-5), lo, hi, ramp) == 0);
    CHECK_NEAR(wfw_dead_zone(N_Q16(10), lo, hi, ramp), 491520L, 1);   /* 15 * 5 / 10 = 7.5 N */
    CHECK_NEAR(wfw_dead_zone(N_Q16(-12), lo, hi, ramp), -688128L, 1); /* -15 * 7 / 10 = -10.5 */
    CHECK(wfw_dead_zone(N_Q16(15), lo, hi, ramp) == N_Q16(15));
    CHECK(wfw_dead_zone(N_Q16(-20), lo, hi, ramp) == N_Q16(-20));
    /* continuity at both ends of the ramp */
    CHECK_NEAR(wfw_dead_zone(N_Q16(5) + 1, lo, hi, ramp), 1, 2);
    CHECK_NEAR(wfw_dead_zone(N_Q16(15) - 1, lo, hi, ramp), N_Q16(15), 2);
    /* hard threshold: lower = upper */
    CHECK(wfw_dead_zone(N_Q16(8), N_Q16(8), N_Q16(8), wq_from_q(0, 30)) == 0);
    CHECK(wfw_dead_zone(N_Q16(8) + 1, N_Q16(8), N_Q16(8), wq_from_q(0, 30)) == N_Q16(8) + 1);
    CHECK(wfw_dead_zone(INT32_MIN, lo, hi, ramp) == INT32_MIN);
}

static wfw_params default_params(void)
{
    wfw_params p;
    p.rate_hz = 1000;
    p.encoder_counts_per_rev = 57344;
    p.gyro_nrad_s_per_lsb = 133231;
    p.accel_nm_s2_per_lsb = 10000000;
    p.hfmc_enabled = 1;
    p.h_urad_per_ns = -400000;
    p.dead_zone_lower_mn = 5000;
    p.dead_zone_upper_mn = 15000;
    p.observer = 0;
    p.observer_pole_mrad_s = 20000;
    return p;
}

static void test_controller_closed_forms(void)
{
    static wfw_controller c;
    wfw_params p = default_params();
    wfw_raw raw;
    wfw_output o;
    static const int32_t kd[4] = WIPRIG_K_D_Q;
    int k;
    p.hfmc_enabled = 0;
    wfw_controller_configure(&c, &p);
    /* At rest upright, counters at 0: x = 0 after calibration, u = 0, F_hat = 0. */
    raw.encoder_left = 0;
    raw.encoder_right = 0;
    raw.gyro = 0;
    raw.accel_x = 0;
    raw.accel_z = 981;
    for (k = 0; k < 300; k++) {
        wfw_controller_step(&c, &raw, &o);
        CHECK(o.calibrating == (k < 200));
    }
    CHECK(o.voltage == 0 && o.fd_hat == 0 && o.x[0] == 0 && o.x[2] == 0);
    /* A steady lean: accel_x = -g sin(theta) 100 LSB: with theta = 0.05 rad,
     * accel_x = round(-981 sin 0.05) = -49, accel_z = round(981 cos 0.05) = 980;
     * theta_acc = atan2(49, 980) = 0.0499584 rad. After 40 s (20 tau) theta is there. */
    raw.accel_x = -49;
    raw.accel_z = 980;
    for (k = 0; k < 40000; k++) {
        wfw_controller_step(&c, &raw, &o);
    }
    CHECK_NEAR(o.x[2], 838164L, 2); /* round(atan2(49, 980) 2^24); 20 tau: settled */
    /* phi = rel + theta = theta (encoders at 0); u = -K_d . [theta, 0, theta, 0], saturated */
    {
        int64_t u = -(((int64_t)kd[0] + kd[2]) * o.x[2]); /* Q22 * Q24 = Q46 */
        int64_t u24 = q_shr_round(u, 22);
        int64_t vmax = (int64_t)24 << 24;
        if (u24 > vmax) {
            u24 = vmax;
        }
        CHECK_NEAR(o.voltage, u24, 64);
    }
    /* Encoder wrap: counters crossing +2^31 give the same phi as small ones. */
    {
        static wfw_controller c2;
        wfw_output o1, o2;
        wfw_raw r1 = raw, r2 = raw;
        wfw_controller_configure(&c, &p);
        wfw_controller_configure(&c2, &p);
        for (k = 0; k < 100; k++) {
            r1.encoder_left = k * 100;
            r1.encoder_right = k * 100;
            r2.encoder_left = (int32_t)(2147483647L - 5000L + k * 100L - (k * 100L > 5000L ? 4294967296LL : 0));
            r2.encoder_right = r2.encoder_left;
            wfw_controller_step(&c, &r1, &o1);
            wfw_controller_step(&c2, &r2, &o2);
            CHECK(o1.x[1] == o2.x[1]);
        }
    }
}

/* ---- session ------------------------------------------------------------------------------ */

#define MAX_REPLIES 16
typedef struct {
    int n;
    wp_frame f[MAX_REPLIES];
} replies;

static uint_least32_t rig_seq;

static void collect(wfw_outbox *out, replies *r)
{
    wp_decoder d;
    size_t i;
    wp_decoder_init(&d);
    r->n = 0;
    for (i = 0; i < out->len; i++) {
        wp_frame f;
        if (wp_decoder_feed(&d, out->buf[i], &f) == WP_OK && r->n < MAX_REPLIES) {
            r->f[r->n++] = f;
        }
    }
    CHECK(wp_stats_errors(&d.stats) == 0);
    out->len = 0;
    out->frames = 0;
}

/* Encodes a rig frame with the protocol library, decodes it as the DUT's decoder would, and
 * hands it to the session; returns the replies. */
static void deliver(wfw_session *s, unsigned int type, const wp_message *m, uint64_t now,
                    replies *r)
{
    static wfw_outbox out;
    wp_octet wire[WP_MAX_FRAME_LEN];
    wp_frame f;
    size_t n = wp_encode_msg(type, rig_seq++, m, wire, WP_MAX_FRAME_LEN);
    CHECK(n > 0u);
    CHECK(wp_decode_frame(wire, n, &f) == WP_OK);
    wfw_session_on_frame(s, &f, now, &out);
    collect(&out, r);
}

static void poll_at(wfw_session *s, uint64_t now, replies *r)
{
    static wfw_outbox out;
    wfw_session_poll(s, now, &out);
    collect(&out, r);
}

static wp_message hello_msg(uint_least8_t version, uint_least32_t rate)
{
    wp_message m;
    memset(&m, 0, sizeof m);
    m.hello.protocol_version = version;
    m.hello.sample_rate_hz = rate;
    m.hello.encoder_counts_per_rev = 57344;
    m.hello.gyro_nrad_s_per_lsb = 133231;
    m.hello.accel_nm_s2_per_lsb = 10000000;
    return m;
}

static wp_message sensor_msg(int32_t el, int32_t er, int16_t gyro, int16_t ax, int16_t az)
{
    wp_message m;
    memset(&m, 0, sizeof m);
    m.sensor_frame.encoder_left = el;
    m.sensor_frame.encoder_right = er;
    m.sensor_frame.gyro = gyro;
    m.sensor_frame.accel_x = ax;
    m.sensor_frame.accel_z = az;
    return m;
}

static wp_message command_msg(unsigned int kind, unsigned int wd)
{
    wp_message m;
    memset(&m, 0, sizeof m);
    m.command.kind = (uint_least8_t)kind;
    m.command.watchdog_ms = (uint_least16_t)wd;
    return m;
}

static wp_message configure_msg(unsigned int mask, unsigned int hfmc, unsigned int obs, int32_t h,
                                uint32_t lo, uint32_t hi, int32_t pole)
{
    wp_message m;
    memset(&m, 0, sizeof m);
    m.configure.field_mask = (uint_least16_t)mask;
    m.configure.hfmc_enabled = (uint_least8_t)hfmc;
    m.configure.observer = (uint_least8_t)obs;
    m.configure.h_gain_urad_per_ns = h;
    m.configure.dead_zone_lower_mn = lo;
    m.configure.dead_zone_upper_mn = hi;
    m.configure.observer_pole_mrad_s = pole;
    return m;
}

static void expect_refused(wfw_session *s, wp_message m, uint64_t now, unsigned int reason,
                           unsigned int field)
{
    replies r;
    uint_least32_t seq = rig_seq;
    deliver(s, WP_MSG_CONFIGURE, &m, now, &r);
    CHECK(r.n == 1);
    CHECK(r.f[0].msg_type == WP_MSG_CONFIGURE_REFUSED);
    CHECK(r.f[0].seq == seq);
    CHECK(r.f[0].msg.configure_refused.reason == reason);
    CHECK(r.f[0].msg.configure_refused.field == field);
}

static void test_session(void)
{
    static wfw_session s;
    wfw_settings d;
    replies r;
    wp_message m;
    uint64_t t = 1000000;
    uint_least32_t seq;
    int k;
    wfw_default_settings(&d);
    CHECK(d.observer_pole_mrad_s == 20000);
    wfw_session_init(&s, &d);
    rig_seq = 0;

    /* Unlinked: Configure refused NotReady; SensorFrame: no reply, one Protocol fault/s. */
    expect_refused(&s, configure_msg(WP_CFG_HFMC_ENABLED, 0, 0, 0, 0, 0, 0), t, WP_REFUSE_NOT_READY,
                   WP_CFG_FIELD_NONE);
    m = sensor_msg(0, 0, 0, 0, 981);
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_FAULT && r.f[0].msg.fault.code == WP_FAULT_PROTOCOL &&
          r.f[0].msg.fault.detail == 4u);
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t + 500000, &r);
    CHECK(r.n == 0);
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t + 1000000, &r);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_FAULT);
    t += 1000000;

    /* Hello refusals: version, rate (not the header's), scale. */
    m = hello_msg(2, 1000);
    deliver(&s, WP_MSG_HELLO, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg.hello_ack.status == WP_HELLO_VERSION_UNSUPPORTED);
    m = hello_msg(1, 500);
    deliver(&s, WP_MSG_HELLO, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg.hello_ack.status == WP_HELLO_RATE_UNSUPPORTED);
    m = hello_msg(1, 0);
    deliver(&s, WP_MSG_HELLO, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg.hello_ack.status == WP_HELLO_RATE_UNSUPPORTED);
    m = hello_msg(1, 1000);
    m.hello.gyro_nrad_s_per_lsb = 0;
    deliver(&s, WP_MSG_HELLO, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg.hello_ack.status == WP_HELLO_SCALE_UNSUPPORTED);
    CHECK(s.state == WFW_UNLINKED);

    /* Hello OK */
    seq = rig_seq;
    m = hello_msg(1, 1000);
    deliver(&s, WP_MSG_HELLO, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_HELLO_ACK && r.f[0].seq == seq);
    {
        const wp_hello_ack *a = &r.f[0].msg.hello_ack;
        const char *name = WFW_FIRMWARE_NAME;
        unsigned int i;
        CHECK(a->status == WP_HELLO_OK && a->protocol_version == 1u);
        CHECK(a->capabilities == 0x7FFu);
        CHECK(a->firmware_major == 0u && a->firmware_minor == 1u && a->firmware_patch == 0u);
        for (i = 0; i < WP_FIRMWARE_NAME_LEN; i++) {
            unsigned int want = i < strlen(name) ? (unsigned int)name[i] : 0u;
            CHECK(a->firmware_name[i] == want);
        }
    }
    CHECK(s.state == WFW_IDLE);

    /* Configure: all or nothing, refusals name the field (checked in field order). */
    expect_refused(&s, configure_msg(WP_CFG_HFMC_ENABLED | WP_CFG_H_GAIN, 0, 0, 1, 0, 0, 0), t,
                   WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_H_GAIN);
    CHECK(s.settings.hfmc_enabled == 1); /* nothing applied */
    expect_refused(&s, configure_msg(WP_CFG_H_GAIN, 0, 0, -10000001L, 0, 0, 0), t,
                   WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_H_GAIN);
    expect_refused(&s, configure_msg(WP_CFG_OBSERVER, 0, 3, 0, 0, 0, 0), t, WP_REFUSE_OUT_OF_RANGE,
                   WP_CFG_FIELD_OBSERVER);
    expect_refused(&s, configure_msg(WP_CFG_DEAD_ZONE, 0, 0, 0, 6000, 5000, 0), t,
                   WP_REFUSE_INCONSISTENT, WP_CFG_FIELD_DEAD_ZONE);
    expect_refused(&s, configure_msg(WP_CFG_OBSERVER_POLE, 0, 0, 0, 0, 0, 0), t,
                   WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_OBSERVER_POLE);
    expect_refused(&s, configure_msg(WP_CFG_OBSERVER_POLE, 0, 0, 0, 0, 0, 20000), t,
                   WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_OBSERVER_POLE);
    expect_refused(&s, configure_msg(WP_CFG_OBSERVER_POLE, 0, 0, 0, 0, 0, -2000001L), t,
                   WP_REFUSE_OUT_OF_RANGE, WP_CFG_FIELD_OBSERVER_POLE);
    seq = rig_seq;
    m = configure_msg(0x1F, 0, 1, -600000L, 2000, 12000, -50000L);
    deliver(&s, WP_MSG_CONFIGURE, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_CONFIGURE_ACK && r.f[0].seq == seq &&
          r.f[0].msg.configure_ack.applied_mask == 0x1Fu);
    CHECK(s.settings.hfmc_enabled == 0 && s.settings.observer == 1 &&
          s.settings.h_urad_per_ns == -600000L && s.settings.observer_pole_mrad_s == 50000);

    /* Idle: replies without RUNNING, motors 0; HFMC_ENABLED follows the setting. */
    seq = rig_seq;
    m = sensor_msg(0, 0, 0, 0, 981);
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_ACTUATOR_FRAME && r.f[0].seq == seq);
    CHECK(r.f[0].msg.actuator_frame.status == 0u && r.f[0].msg.actuator_frame.motor_left_mv == 0);

    /* Reset restores the defaults. */
    m = command_msg(WP_CMD_RESET, 0);
    deliver(&s, WP_MSG_COMMAND, &m, t, &r);
    CHECK(r.n == 0 && s.state == WFW_IDLE && s.settings.hfmc_enabled == 1 &&
          s.settings.observer_pole_mrad_s == 20000);

    /* Start: RUNNING + BIAS_CALIBRATING, motors 0 while calibrating. */
    m = command_msg(WP_CMD_START, 0);
    deliver(&s, WP_MSG_COMMAND, &m, t, &r);
    CHECK(s.state == WFW_RUNNING && s.watchdog_us == 100000u);
    for (k = 0; k < 250; k++) {
        t += 1000;
        m = sensor_msg(0, 0, 3, -49, 980);
        deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
        CHECK(r.n == 1);
        if (k < 200) {
            CHECK(r.f[0].msg.actuator_frame.status ==
                  (WP_STATUS_RUNNING | WP_STATUS_BIAS_CALIBRATING | WP_STATUS_HFMC_ENABLED));
            CHECK(r.f[0].msg.actuator_frame.motor_left_mv == 0);
        }
        poll_at(&s, t, &r);
        CHECK(r.n == 0);
    }
    CHECK(r.n == 0);
    m = sensor_msg(0, 0, 3, -49, 980);
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
    CHECK(r.f[0].msg.actuator_frame.status & WP_STATUS_RUNNING);
    CHECK(r.f[0].msg.actuator_frame.motor_left_mv != 0);
    CHECK(r.f[0].msg.actuator_frame.motor_left_mv == r.f[0].msg.actuator_frame.motor_right_mv);
    CHECK_NEAR(r.f[0].msg.actuator_frame.theta_hat_urad, 49958L, 3000); /* toward atan2(49, 980) */

    /* Busy while running. */
    expect_refused(&s, configure_msg(WP_CFG_HFMC_ENABLED, 0, 0, 0, 0, 0, 0), t, WP_REFUSE_BUSY,
                   WP_CFG_FIELD_NONE);

    /* Sequence gap: flagged once. */
    rig_seq += 3;
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
    CHECK(r.f[0].msg.actuator_frame.status & WP_STATUS_SEQ_GAP);
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
    CHECK(!(r.f[0].msg.actuator_frame.status & WP_STATUS_SEQ_GAP));

    /* Heartbeats do not feed the watchdog: 100 ms without sensors -> safe state. */
    {
        wp_message hb;
        memset(&hb, 0, sizeof hb);
        deliver(&s, WP_MSG_RIG_HEARTBEAT, &hb, t + 50000, &r);
        CHECK(r.n == 0);
    }
    poll_at(&s, t + 99000, &r);
    CHECK(r.n == 0 && s.state == WFW_RUNNING);
    seq = rig_seq - 1;
    poll_at(&s, t + 100000, &r);
    CHECK(s.state == WFW_SAFE);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_FAULT &&
          r.f[0].msg.fault.code == WP_FAULT_SENSOR_TIMEOUT && r.f[0].msg.fault.detail == 100u &&
          r.f[0].seq == seq);
    t += 100000;
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
    CHECK(r.f[0].msg.actuator_frame.status ==
          (WP_STATUS_SAFE_STATE | WP_STATUS_FAULT_LATCHED | WP_STATUS_HFMC_ENABLED));
    CHECK(r.f[0].msg.actuator_frame.motor_left_mv == 0);
    m = command_msg(WP_CMD_START, 0);
    deliver(&s, WP_MSG_COMMAND, &m, t, &r);
    CHECK(s.state == WFW_SAFE); /* Start ignored in Safe */
    expect_refused(&s, configure_msg(WP_CFG_HFMC_ENABLED, 0, 0, 0, 0, 0, 0), t, WP_REFUSE_BUSY,
                   WP_CFG_FIELD_NONE);
    m = command_msg(WP_CMD_RESET, 0);
    deliver(&s, WP_MSG_COMMAND, &m, t, &r);
    CHECK(s.state == WFW_IDLE && s.fault_latched == 0);

    /* Heartbeat after 100 ms without sending; link timeout after 1 s without receiving. */
    poll_at(&s, t + 100000, &r);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_DUT_HEARTBEAT &&
          r.f[0].msg.dut_heartbeat.status == WP_STATUS_HFMC_ENABLED &&
          r.f[0].msg.dut_heartbeat.uptime_ms == (uint_least32_t)((t + 100000) / 1000));
    poll_at(&s, t + 150000, &r);
    CHECK(r.n == 0);
    poll_at(&s, t + 999000, &r);
    CHECK(s.state == WFW_IDLE);
    poll_at(&s, t + 1000000, &r);
    CHECK(s.state == WFW_UNLINKED);
    t += 1000000;
    m = sensor_msg(0, 0, 0, 0, 981);
    deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
    CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_FAULT);

    /* A DUT-to-rig message arriving at the DUT: Fault Protocol with its type. */
    {
        wp_message a;
        memset(&a, 0, sizeof a);
        deliver(&s, WP_MSG_CONFIGURE_ACK, &a, t, &r);
        CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_FAULT &&
              r.f[0].msg.fault.code == WP_FAULT_PROTOCOL && r.f[0].msg.fault.detail == 0x82u);
    }

    /* Start with an explicit watchdog. */
    m = hello_msg(1, 1000);
    deliver(&s, WP_MSG_HELLO, &m, t, &r);
    m = command_msg(WP_CMD_START, 250);
    deliver(&s, WP_MSG_COMMAND, &m, t, &r);
    CHECK(s.state == WFW_RUNNING && s.watchdog_us == 250000u);
    m = command_msg(WP_CMD_STOP, 0);
    deliver(&s, WP_MSG_COMMAND, &m, t, &r);
    CHECK(s.state == WFW_IDLE);
    /* Hello while running stops. */
    m = command_msg(WP_CMD_START, 0);
    deliver(&s, WP_MSG_COMMAND, &m, t, &r);
    m = hello_msg(1, 1000);
    deliver(&s, WP_MSG_HELLO, &m, t, &r);
    CHECK(s.state == WFW_IDLE);
}

/* ---- against the Rust firmware's replies (open loop, test/ref_rust.h) --------------------- */

static void test_against_rust(void)
{
    int cse;
    for (cse = 0; cse < REF_CASES; cse++) {
        static wfw_session s;
        wfw_settings d;
        replies r;
        wp_message m;
        uint64_t t = 5000000;
        int k, worst[5] = {0, 0, 0, 0, 0}, status_diff = 0;
        wfw_default_settings(&d);
        wfw_session_init(&s, &d);
        rig_seq = 0;
        m = hello_msg(1, REF_RATE);
        m.hello.encoder_counts_per_rev = REF_CPR;
        m.hello.gyro_nrad_s_per_lsb = REF_GYRO_NRAD;
        m.hello.accel_nm_s2_per_lsb = REF_ACCEL_NM;
        deliver(&s, WP_MSG_HELLO, &m, t, &r);
        CHECK(r.n == 1 && r.f[0].msg.hello_ack.status == WP_HELLO_OK);
        if (ref_configure[cse][0] != 0) {
            m = configure_msg((unsigned int)ref_configure[cse][0], (unsigned int)ref_configure[cse][1],
                              (unsigned int)ref_configure[cse][2], ref_configure[cse][3],
                              (uint32_t)ref_configure[cse][4], (uint32_t)ref_configure[cse][5],
                              ref_configure[cse][6]);
            deliver(&s, WP_MSG_CONFIGURE, &m, t, &r);
            CHECK(r.n == 1 && r.f[0].msg_type == WP_MSG_CONFIGURE_ACK);
        }
        m = command_msg(WP_CMD_START, 60000);
        deliver(&s, WP_MSG_COMMAND, &m, t, &r);
        for (k = 0; k < REF_N; k++) {
            const wp_actuator_frame *a;
            t += 1000;
            m = sensor_msg(ref_sensors[k][0], ref_sensors[k][1], (int16_t)ref_sensors[k][2],
                           (int16_t)ref_sensors[k][3], (int16_t)ref_sensors[k][4]);
            deliver(&s, WP_MSG_SENSOR_FRAME, &m, t, &r);
            CHECK(r.n == 1);
            if (k % REF_STRIDE != 0 || r.n != 1) {
                continue;
            }
            a = &r.f[0].msg.actuator_frame;
            {
                const int32_t *w = ref_replies[cse][k / REF_STRIDE];
                int32_t got[5];
                int i;
                got[0] = a->motor_left_mv;
                got[1] = a->fd_hat_mn;
                got[2] = a->theta_hat_urad;
                got[3] = a->phi_ref_urad;
                for (i = 0; i < 4; i++) {
                    int dlt = abs(got[i] - w[i]);
                    if (dlt > worst[i]) {
                        worst[i] = dlt;
                    }
                }
                if ((unsigned int)a->status != (unsigned int)w[4]) {
                    status_diff++;
                    /* Only threshold flags may differ. */
                    CHECK((((unsigned int)a->status ^ (unsigned int)w[4]) &
                           ~(WP_STATUS_HFMC_ACTIVE | WP_STATUS_SATURATED)) == 0u);
                }
            }
        }
        printf("   vs Rust, case %d: max |diff| motor %d mV, F_hat %d mN, theta %d urad, phi_ref %d "
               "urad; status differs in %d of %d checked samples\n",
               cse, worst[0], worst[1], worst[2], worst[3], status_diff, REF_N / REF_STRIDE);
        CHECK(worst[0] <= 3);
        CHECK(worst[1] <= 5);
        CHECK(worst[2] <= 4);
        CHECK(worst[3] <= 100);
        CHECK(status_diff <= 2);
    }
}

/* ---- the main loop on a scripted HAL -------------------------------------------------------- */

static wp_octet hal_in[512];
static size_t hal_in_len, hal_in_pos;
static wp_octet hal_out[1024];
static size_t hal_out_len;
static uint64_t hal_now;

long wfw_hal_uart_read(wp_octet *buf, size_t cap, uint_least32_t timeout_us)
{
    size_t n = 0;
    hal_now += timeout_us;
    if (hal_in_pos >= hal_in_len) {
        return WFW_HAL_CLOSED; /* the rig hung up */
    }
    while (n < cap && n < 7u && hal_in_pos < hal_in_len) { /* odd chunks: frames split */
        buf[n++] = hal_in[hal_in_pos++];
    }
    return (long)n;
}

int wfw_hal_uart_write(const wp_octet *buf, size_t len)
{
    size_t i;
    for (i = 0; i < len && hal_out_len < sizeof hal_out / sizeof hal_out[0]; i++) {
        hal_out[hal_out_len++] = buf[i];
    }
    return 0;
}

uint64_t wfw_hal_tick_us(void)
{
    return hal_now;
}

int wfw_hal_stop_requested(void)
{
    return 0;
}

static void script(unsigned int type, uint_least32_t seq, const wp_message *m)
{
    hal_in_len += wp_encode_msg(type, seq, m, hal_in + hal_in_len, sizeof hal_in / sizeof hal_in[0] - hal_in_len);
}

static void test_loop(void)
{
    static wfw_session s;
    wfw_settings d;
    wfw_loop_summary sum;
    wp_message m;
    wp_decoder dec;
    size_t i;
    int acks = 0, acts = 0;
    wfw_default_settings(&d);
    wfw_session_init(&s, &d);
    hal_in_len = hal_in_pos = hal_out_len = 0;
    hal_now = 0;
    m = hello_msg(1, 1000);
    script(WP_MSG_HELLO, 0, &m);
    m = command_msg(WP_CMD_START, 0);
    script(WP_MSG_COMMAND, 1, &m);
    m = sensor_msg(5, 5, 0, 0, 981);
    script(WP_MSG_SENSOR_FRAME, 2, &m);
    script(WP_MSG_SENSOR_FRAME, 3, &m);
    hal_in[hal_in_len++] = 0x55; /* garbage, then a delimiter: one decode error */
    hal_in[hal_in_len++] = 0x00;
    wfw_loop_run(&s, &sum);
    CHECK(sum.end == WFW_END_PORT_CLOSED);
    CHECK(sum.frames_in == 4u && sum.frames_out == 3u);
    CHECK(wp_stats_errors(&sum.decoder) == 1u);
    CHECK(hal_out_len > 0u && hal_out[0] == 0u); /* the leading flush octet */
    wp_decoder_init(&dec);
    for (i = 0; i < hal_out_len; i++) {
        wp_frame f;
        if (wp_decoder_feed(&dec, hal_out[i], &f) == WP_OK) {
            if (f.msg_type == WP_MSG_HELLO_ACK && f.seq == 0u) {
                acks++;
            }
            if (f.msg_type == WP_MSG_ACTUATOR_FRAME && (f.seq == 2u || f.seq == 3u) &&
                (f.msg.actuator_frame.status & WP_STATUS_RUNNING)) {
                acts++;
            }
        }
    }
    CHECK(acks == 1 && acts == 2);
}

int main(void)
{
    test_loop();
    test_q_arithmetic();
    test_observer_coefficients();
    test_dead_zone();
    test_controller_closed_forms();
    test_session();
    test_against_rust();
    if (failures) {
        fprintf(stderr, "FAILED: %d of %d checks\n", failures, checks);
        return 1;
    }
    printf("   %d checks passed\n", checks);
    return 0;
}
