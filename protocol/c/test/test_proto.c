/*
 * Tests of the C protocol library against the golden vectors and SPEC.md.
 *
 *     test_proto VECTOR_DIR
 *
 * VECTOR_DIR holds vectors.txt, lenient.txt and invalid.txt (protocol/vectors).
 * Every vectors.txt line must encode to exactly its octets and decode to
 * exactly its fields; lenient.txt lines must decode to their listed fields;
 * invalid.txt lines must be rejected with their classification (one-shot and
 * streaming). Then unit tests: CRC, COBS edge cases, payload canonicalisation,
 * the streaming decoder (byte by byte, chunked, garbage + resync, counters),
 * and the link budget. Exits 0 only if every check passed.
 *
 * The vector files are parsed as SPEC.md section 17 suggests: strtok on '|',
 * fields with sscanf("%31[^=]=%63s"), octets with sscanf("%2x").
 */
#include "wiprig_proto.h"

#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------------- */
/* Harness                                                                   */
/* ------------------------------------------------------------------------- */

static unsigned long checks;
static unsigned long failures;

#define CHECK(cond) check_at((cond) != 0, #cond, "", __FILE__, __LINE__)
/* CHECKN: as CHECK, naming the vector or case in the message. */
#define CHECKN(cond, name) check_at((cond) != 0, #cond, (name), __FILE__, __LINE__)

static void check_at(int ok, const char *expr, const char *name, const char *file, int line)
{
    checks++;
    if (!ok) {
        failures++;
        fprintf(stderr, "%s:%d: FAILED%s%s: %s\n", file, line, name[0] ? " for " : "", name, expr);
    }
}

/* xorshift32: deterministic pseudo-random numbers for the randomised tests. */
static uint_least32_t rng_state = UINT32_C(0x12345678);

static uint_least32_t rnd(void)
{
    uint_least32_t x = rng_state;
    x ^= (x << 13) & UINT32_C(0xFFFFFFFF);
    x ^= x >> 17;
    x ^= (x << 5) & UINT32_C(0xFFFFFFFF);
    rng_state = x & UINT32_C(0xFFFFFFFF);
    return rng_state;
}

static unsigned int rnd_below(unsigned int n)
{
    return (unsigned int)(rnd() % n);
}

static wp_octet rnd_octet(void)
{
    return (wp_octet)(rnd() & 0xFFu);
}

/* Portable two's-complement reinterpretation for building test values. */
static int_least32_t as_i32(uint_least32_t u)
{
    u &= UINT32_C(0xFFFFFFFF);
    if (u & UINT32_C(0x80000000)) {
        return (int_least32_t)(u - UINT32_C(0x80000000)) - INT32_C(0x7FFFFFFF) - 1;
    }
    return (int_least32_t)u;
}

static int_least16_t as_i16(uint_least32_t u)
{
    u &= 0xFFFFu;
    if (u & 0x8000u) {
        return (int_least16_t)((int_least16_t)(u - 0x8000u) - 0x7FFF - 1);
    }
    return (int_least16_t)u;
}

/* 1 if v is an octet 0x01..0xFF with the upper bits of its word clear. */
static int nonzero_octet(unsigned long v)
{
    return v != 0u && v <= 0xFFu;
}

/* Octets of an ASCII string (the host's char is 8-bit ASCII). */
static size_t ascii_octets(const char *s, wp_octet *out)
{
    size_t n = strlen(s);
    size_t i;
    for (i = 0; i < n; i++) {
        out[i] = (wp_octet)((unsigned char)s[i]);
    }
    return n;
}

/* ------------------------------------------------------------------------- */
/* Frame <-> (name, value) lists, in the vector files' field order           */
/* ------------------------------------------------------------------------- */

#define MAX_FIELDS 16

typedef struct {
    char key[32];
    char value[64];
} kv;

typedef struct {
    kv item[MAX_FIELDS];
    int n;
} kv_list;

static void kv_add(kv_list *l, const char *key, const char *value)
{
    if (l->n < MAX_FIELDS) {
        snprintf(l->item[l->n].key, sizeof l->item[l->n].key, "%s", key);
        snprintf(l->item[l->n].value, sizeof l->item[l->n].value, "%s", value);
        l->n++;
    }
}

static void kv_u(kv_list *l, const char *key, unsigned long v)
{
    char buf[32];
    snprintf(buf, sizeof buf, "%lu", v);
    kv_add(l, key, buf);
}

static void kv_i(kv_list *l, const char *key, long v)
{
    char buf[32];
    snprintf(buf, sizeof buf, "%ld", v);
    kv_add(l, key, buf);
}

/* The wire fields of a frame: header version and seq, then SPEC.md section 8's table. */
static void list_fields(const wp_frame *f, kv_list *l)
{
    l->n = 0;
    kv_u(l, "version", f->version);
    kv_u(l, "seq", f->seq);
    switch (f->msg_type) {
    case WP_MSG_HELLO: {
        const wp_hello *m = &f->msg.hello;
        kv_u(l, "protocol_version", m->protocol_version);
        kv_u(l, "sample_rate_hz", m->sample_rate_hz);
        kv_u(l, "encoder_counts_per_rev", m->encoder_counts_per_rev);
        kv_u(l, "gyro_nrad_s_per_lsb", m->gyro_nrad_s_per_lsb);
        kv_u(l, "accel_nm_s2_per_lsb", m->accel_nm_s2_per_lsb);
        break;
    }
    case WP_MSG_CONFIGURE: {
        const wp_configure *m = &f->msg.configure;
        kv_u(l, "field_mask", m->field_mask);
        kv_u(l, "hfmc_enabled", m->hfmc_enabled);
        kv_u(l, "observer", m->observer);
        kv_i(l, "h_gain_urad_per_ns", m->h_gain_urad_per_ns);
        kv_u(l, "dead_zone_lower_mn", m->dead_zone_lower_mn);
        kv_u(l, "dead_zone_upper_mn", m->dead_zone_upper_mn);
        kv_i(l, "observer_pole_mrad_s", m->observer_pole_mrad_s);
        break;
    }
    case WP_MSG_COMMAND:
        kv_u(l, "kind", f->msg.command.kind);
        kv_u(l, "watchdog_ms", f->msg.command.watchdog_ms);
        break;
    case WP_MSG_SENSOR_FRAME: {
        const wp_sensor_frame *m = &f->msg.sensor_frame;
        kv_i(l, "encoder_left", m->encoder_left);
        kv_i(l, "encoder_right", m->encoder_right);
        kv_i(l, "gyro", m->gyro);
        kv_i(l, "accel_x", m->accel_x);
        kv_i(l, "accel_z", m->accel_z);
        kv_u(l, "rig_tick_us", m->rig_tick_us);
        break;
    }
    case WP_MSG_RIG_HEARTBEAT:
        kv_u(l, "uptime_ms", f->msg.rig_heartbeat.uptime_ms);
        break;
    case WP_MSG_HELLO_ACK: {
        const wp_hello_ack *m = &f->msg.hello_ack;
        char name[WP_FIRMWARE_NAME_LEN + 1u];
        size_t i;
        for (i = 0; i < WP_FIRMWARE_NAME_LEN && m->firmware_name[i] != 0u; i++) {
            unsigned int c = m->firmware_name[i] & 0xFFu;
            name[i] = (c >= 0x20u && c <= 0x7Eu) ? (char)c : '?';
        }
        name[i] = '\0';
        kv_u(l, "protocol_version", m->protocol_version);
        kv_u(l, "status", m->status);
        kv_add(l, "firmware_name", name);
        kv_u(l, "firmware_major", m->firmware_major);
        kv_u(l, "firmware_minor", m->firmware_minor);
        kv_u(l, "firmware_patch", m->firmware_patch);
        kv_u(l, "capabilities", m->capabilities);
        break;
    }
    case WP_MSG_CONFIGURE_ACK:
        kv_u(l, "applied_mask", f->msg.configure_ack.applied_mask);
        break;
    case WP_MSG_CONFIGURE_REFUSED:
        kv_u(l, "reason", f->msg.configure_refused.reason);
        kv_u(l, "field", f->msg.configure_refused.field);
        break;
    case WP_MSG_ACTUATOR_FRAME: {
        const wp_actuator_frame *m = &f->msg.actuator_frame;
        kv_i(l, "motor_left_mv", m->motor_left_mv);
        kv_i(l, "motor_right_mv", m->motor_right_mv);
        kv_i(l, "fd_hat_mn", m->fd_hat_mn);
        kv_i(l, "theta_hat_urad", m->theta_hat_urad);
        kv_i(l, "phi_ref_urad", m->phi_ref_urad);
        kv_u(l, "status", m->status);
        break;
    }
    case WP_MSG_FAULT:
        kv_u(l, "code", f->msg.fault.code);
        kv_u(l, "detail", f->msg.fault.detail);
        break;
    case WP_MSG_DUT_HEARTBEAT:
        kv_u(l, "uptime_ms", f->msg.dut_heartbeat.uptime_ms);
        kv_u(l, "status", f->msg.dut_heartbeat.status);
        break;
    default:
        break;
    }
}

static int kv_equal(const kv_list *a, const kv_list *b)
{
    int i;
    if (a->n != b->n) {
        return 0;
    }
    for (i = 0; i < a->n; i++) {
        if (strcmp(a->item[i].key, b->item[i].key) != 0 || strcmp(a->item[i].value, b->item[i].value) != 0) {
            return 0;
        }
    }
    return 1;
}

static const char *kv_find(const kv_list *l, const char *key)
{
    int i;
    for (i = 0; i < l->n; i++) {
        if (strcmp(l->item[i].key, key) == 0) {
            return l->item[i].value;
        }
    }
    return NULL;
}

static int frames_equal(const wp_frame *a, const wp_frame *b)
{
    kv_list la;
    kv_list lb;
    if (a->msg_type != b->msg_type) {
        return 0;
    }
    list_fields(a, &la);
    list_fields(b, &lb);
    return kv_equal(&la, &lb);
}

#define U8_MAX_ 255LL
#define U16_MAX_ 65535LL
#define U32_MAX_ 4294967295LL
#define I16_MIN_ (-32768LL)
#define I16_MAX_ 32767LL
#define I32_MIN_ (-2147483647LL - 1LL)
#define I32_MAX_ 2147483647LL

/* Sets one field of m (declared in the enclosing block) from v, checking its range. */
#define SET(field, lo, hi, type)                                                                          \
    if (strcmp(key, #field) == 0) {                                                                       \
        if (v < (lo) || v > (hi)) {                                                                       \
            return 0;                                                                                     \
        }                                                                                                 \
        m->field = (type)v;                                                                               \
        return 1;                                                                                         \
    }

/* Sets field `key` of f (whose msg_type is set) from its text; 0 if unknown or out of range. */
static int set_field(wp_frame *f, const char *key, const char *text)
{
    long long v;
    char *end = NULL;

    if (f->msg_type == WP_MSG_HELLO_ACK && strcmp(key, "firmware_name") == 0) {
        size_t n = strlen(text);
        size_t i;
        if (n > WP_FIRMWARE_NAME_LEN) {
            return 0;
        }
        for (i = 0; i < WP_FIRMWARE_NAME_LEN; i++) {
            f->msg.hello_ack.firmware_name[i] = (wp_octet)(i < n ? (unsigned char)text[i] : 0u);
        }
        return 1;
    }
    errno = 0;
    v = strtoll(text, &end, 10);
    if (errno != 0 || end == text || *end != '\0') {
        return 0;
    }
    if (strcmp(key, "version") == 0) {
        if (v < 0 || v > U8_MAX_) {
            return 0;
        }
        f->version = (uint_least8_t)v;
        return 1;
    }
    if (strcmp(key, "seq") == 0) {
        if (v < 0 || v > U32_MAX_) {
            return 0;
        }
        f->seq = (uint_least32_t)v;
        return 1;
    }
    switch (f->msg_type) {
    case WP_MSG_HELLO: {
        wp_hello *m = &f->msg.hello;
        SET(protocol_version, 0, U8_MAX_, uint_least8_t)
        SET(sample_rate_hz, 0, U32_MAX_, uint_least32_t)
        SET(encoder_counts_per_rev, 0, U32_MAX_, uint_least32_t)
        SET(gyro_nrad_s_per_lsb, 0, U32_MAX_, uint_least32_t)
        SET(accel_nm_s2_per_lsb, 0, U32_MAX_, uint_least32_t)
        break;
    }
    case WP_MSG_CONFIGURE: {
        wp_configure *m = &f->msg.configure;
        SET(field_mask, 0, U16_MAX_, uint_least16_t)
        SET(hfmc_enabled, 0, U8_MAX_, uint_least8_t)
        SET(observer, 0, U8_MAX_, uint_least8_t)
        SET(h_gain_urad_per_ns, I32_MIN_, I32_MAX_, int_least32_t)
        SET(dead_zone_lower_mn, 0, U32_MAX_, uint_least32_t)
        SET(dead_zone_upper_mn, 0, U32_MAX_, uint_least32_t)
        SET(observer_pole_mrad_s, I32_MIN_, I32_MAX_, int_least32_t)
        break;
    }
    case WP_MSG_COMMAND: {
        wp_command *m = &f->msg.command;
        SET(kind, 0, U8_MAX_, uint_least8_t)
        SET(watchdog_ms, 0, U16_MAX_, uint_least16_t)
        break;
    }
    case WP_MSG_SENSOR_FRAME: {
        wp_sensor_frame *m = &f->msg.sensor_frame;
        SET(encoder_left, I32_MIN_, I32_MAX_, int_least32_t)
        SET(encoder_right, I32_MIN_, I32_MAX_, int_least32_t)
        SET(gyro, I16_MIN_, I16_MAX_, int_least16_t)
        SET(accel_x, I16_MIN_, I16_MAX_, int_least16_t)
        SET(accel_z, I16_MIN_, I16_MAX_, int_least16_t)
        SET(rig_tick_us, 0, U32_MAX_, uint_least32_t)
        break;
    }
    case WP_MSG_RIG_HEARTBEAT: {
        wp_rig_heartbeat *m = &f->msg.rig_heartbeat;
        SET(uptime_ms, 0, U32_MAX_, uint_least32_t)
        break;
    }
    case WP_MSG_HELLO_ACK: {
        wp_hello_ack *m = &f->msg.hello_ack;
        SET(protocol_version, 0, U8_MAX_, uint_least8_t)
        SET(status, 0, U8_MAX_, uint_least8_t)
        SET(firmware_major, 0, U8_MAX_, uint_least8_t)
        SET(firmware_minor, 0, U8_MAX_, uint_least8_t)
        SET(firmware_patch, 0, U16_MAX_, uint_least16_t)
        SET(capabilities, 0, U32_MAX_, uint_least32_t)
        break;
    }
    case WP_MSG_CONFIGURE_ACK: {
        wp_configure_ack *m = &f->msg.configure_ack;
        SET(applied_mask, 0, U16_MAX_, uint_least16_t)
        break;
    }
    case WP_MSG_CONFIGURE_REFUSED: {
        wp_configure_refused *m = &f->msg.configure_refused;
        SET(reason, 0, U8_MAX_, uint_least8_t)
        SET(field, 0, U8_MAX_, uint_least8_t)
        break;
    }
    case WP_MSG_ACTUATOR_FRAME: {
        wp_actuator_frame *m = &f->msg.actuator_frame;
        SET(motor_left_mv, I16_MIN_, I16_MAX_, int_least16_t)
        SET(motor_right_mv, I16_MIN_, I16_MAX_, int_least16_t)
        SET(fd_hat_mn, I32_MIN_, I32_MAX_, int_least32_t)
        SET(theta_hat_urad, I32_MIN_, I32_MAX_, int_least32_t)
        SET(phi_ref_urad, I32_MIN_, I32_MAX_, int_least32_t)
        SET(status, 0, U16_MAX_, uint_least16_t)
        break;
    }
    case WP_MSG_FAULT: {
        wp_fault *m = &f->msg.fault;
        SET(code, 0, U8_MAX_, uint_least8_t)
        SET(detail, 0, U32_MAX_, uint_least32_t)
        break;
    }
    case WP_MSG_DUT_HEARTBEAT: {
        wp_dut_heartbeat *m = &f->msg.dut_heartbeat;
        SET(uptime_ms, 0, U32_MAX_, uint_least32_t)
        SET(status, 0, U16_MAX_, uint_least16_t)
        break;
    }
    default:
        break;
    }
    return 0;
}

static const unsigned int ALL_TYPES[11] = {
    WP_MSG_HELLO,     WP_MSG_CONFIGURE,         WP_MSG_COMMAND,        WP_MSG_SENSOR_FRAME,
    WP_MSG_RIG_HEARTBEAT, WP_MSG_HELLO_ACK,     WP_MSG_CONFIGURE_ACK,  WP_MSG_CONFIGURE_REFUSED,
    WP_MSG_ACTUATOR_FRAME, WP_MSG_FAULT,        WP_MSG_DUT_HEARTBEAT,
};

static int type_by_name(const char *name, unsigned int *code)
{
    size_t i;
    for (i = 0; i < 11u; i++) {
        if (strcmp(wp_msg_type_name(ALL_TYPES[i]), name) == 0) {
            *code = ALL_TYPES[i];
            return 1;
        }
    }
    return 0;
}

/* ------------------------------------------------------------------------- */
/* Vector file parsing (SPEC.md section 17)                                  */
/* ------------------------------------------------------------------------- */

#define LINE_MAX_ 4096
#define MAX_OCTETS 256

typedef struct {
    char name[64];
    char type_or_error[32];
    kv_list fields;
    wp_octet octets[MAX_OCTETS];
    size_t n_octets;
} vector;

static char *trim(char *s)
{
    char *e;
    while (*s == ' ' || *s == '\t') {
        s++;
    }
    e = s + strlen(s);
    while (e > s && (e[-1] == ' ' || e[-1] == '\t' || e[-1] == '\r' || e[-1] == '\n')) {
        e--;
    }
    *e = '\0';
    return s;
}

/* Parses one content line with `ncols` columns (4 for vectors/lenient, 3 for invalid). 0 on a format error. */
static int parse_line(char *line, int ncols, vector *v)
{
    char *cols[5];
    int n = 0;
    char *tok;

    memset(v, 0, sizeof *v);
    for (tok = strtok(line, "|"); tok != NULL; tok = strtok(NULL, "|")) {
        if (n == 5) {
            return 0;
        }
        cols[n++] = trim(tok);
    }
    if (n != ncols) {
        return 0;
    }
    snprintf(v->name, sizeof v->name, "%s", cols[0]);
    snprintf(v->type_or_error, sizeof v->type_or_error, "%s", cols[1]);
    if (ncols == 4) {
        for (tok = strtok(cols[2], " "); tok != NULL; tok = strtok(NULL, " ")) {
            char key[32];
            char value[64];
            if (sscanf(tok, "%31[^=]=%63s", key, value) != 2) {
                return 0;
            }
            kv_add(&v->fields, key, value);
        }
    }
    for (tok = strtok(cols[ncols - 1], " "); tok != NULL; tok = strtok(NULL, " ")) {
        unsigned int octet;
        if (strlen(tok) != 2u || sscanf(tok, "%2x", &octet) != 1 || v->n_octets == MAX_OCTETS) {
            return 0;
        }
        v->octets[v->n_octets++] = (wp_octet)octet;
    }
    return 1;
}

typedef void (*vector_fn)(const vector *v);

/* Runs fn on every vector of dir/file; returns how many there were (-1 if unreadable or malformed). */
static int for_each_vector(const char *dir, const char *file, int ncols, vector_fn fn)
{
    char path[1024];
    char line[LINE_MAX_];
    FILE *fh;
    int count = 0;
    static vector v;

    snprintf(path, sizeof path, "%s/%s", dir, file);
    fh = fopen(path, "r");
    if (fh == NULL) {
        fprintf(stderr, "cannot open %s\n", path);
        return -1;
    }
    while (fgets(line, sizeof line, fh) != NULL) {
        char *s = trim(line);
        if (*s == '\0' || *s == '#') {
            continue;
        }
        if (!parse_line(s, ncols, &v)) {
            fprintf(stderr, "%s: malformed line: %s\n", path, s);
            fclose(fh);
            return -1;
        }
        fn(&v);
        count++;
    }
    fclose(fh);
    return count;
}

/* ------------------------------------------------------------------------- */
/* Golden vector tests                                                       */
/* ------------------------------------------------------------------------- */

static unsigned int types_seen[11];

/* Decodes octets octet by octet through a fresh streaming decoder; returns the last result. */
static int stream_decode(const wp_octet *octets, size_t n, wp_frame *out, wp_decoder_stats *stats)
{
    wp_decoder d;
    int last = WP_PENDING;
    size_t i;
    wp_decoder_init(&d);
    for (i = 0; i < n; i++) {
        int r = wp_decoder_feed(&d, octets[i], out);
        if (r != WP_PENDING) {
            last = r;
        }
    }
    if (stats != NULL) {
        *stats = d.stats;
    }
    return last;
}

static void exact_vector(const vector *v)
{
    wp_frame want;
    wp_frame got;
    wp_octet wire[WP_MAX_FRAME_LEN + 8u];
    unsigned int type = 0;
    size_t n;
    size_t i;
    int ok = 1;
    int r;
    kv_list fields;

    memset(&want, 0, sizeof want);
    memset(&got, 0, sizeof got);
    CHECKN(type_by_name(v->type_or_error, &type), v->name);
    want.msg_type = (uint_least8_t)type;
    for (i = 0; i < (size_t)v->fields.n; i++) {
        CHECKN(set_field(&want, v->fields.item[i].key, v->fields.item[i].value), v->name);
    }
    for (i = 0; i < 11u; i++) {
        if (ALL_TYPES[i] == type) {
            types_seen[i]++;
        }
    }

    /* encode == exact octets */
    n = wp_encode(&want, wire, sizeof wire / sizeof wire[0]);
    CHECKN(n == v->n_octets, v->name);
    CHECKN(n == wp_wire_len(type), v->name);
    for (i = 0; i < n && i < v->n_octets; i++) {
        ok = ok && wire[i] == v->octets[i];
    }
    CHECKN(ok, v->name);
    if (want.version == WP_PROTOCOL_VERSION) {
        wp_octet wire2[WP_MAX_FRAME_LEN];
        size_t n2 = wp_encode_msg(type, want.seq, &want.msg, wire2, WP_MAX_FRAME_LEN);
        CHECKN(n2 == n && memcmp(wire, wire2, n * sizeof wire[0]) == 0, v->name);
    }

    /* decode == exactly these fields, in this order */
    r = wp_decode_frame(v->octets, v->n_octets, &got);
    CHECKN(r == WP_OK, v->name);
    CHECKN(got.msg_type == type, v->name);
    list_fields(&got, &fields);
    CHECKN(kv_equal(&fields, &v->fields), v->name);
    /* also without the delimiter */
    memset(&got, 0, sizeof got);
    CHECKN(wp_decode_frame(v->octets, v->n_octets - 1u, &got) == WP_OK && frames_equal(&got, &want), v->name);

    /* and through the streaming decoder, octet by octet */
    memset(&got, 0, sizeof got);
    CHECKN(stream_decode(v->octets, v->n_octets, &got, NULL) == WP_OK, v->name);
    CHECKN(frames_equal(&got, &want), v->name);
}

static void lenient_vector(const vector *v)
{
    wp_frame got;
    kv_list fields;
    unsigned int type = 0;
    int i;
    wp_octet wire[WP_MAX_FRAME_LEN];
    size_t n;

    memset(&got, 0, sizeof got);
    CHECKN(type_by_name(v->type_or_error, &type), v->name);
    CHECKN(wp_decode_frame(v->octets, v->n_octets, &got) == WP_OK, v->name);
    CHECKN(got.msg_type == type, v->name);
    list_fields(&got, &fields);
    for (i = 0; i < v->fields.n; i++) {
        const char *value = kv_find(&fields, v->fields.item[i].key);
        CHECKN(value != NULL && strcmp(value, v->fields.item[i].value) == 0, v->name);
    }
    /* Not canonical: re-encoding gives different octets (reserved / unmasked values become 0). */
    n = wp_encode(&got, wire, WP_MAX_FRAME_LEN);
    CHECKN(n == v->n_octets, v->name);
    CHECKN(memcmp(wire, v->octets, n * sizeof wire[0]) != 0, v->name);
    memset(&got, 0, sizeof got);
    CHECKN(stream_decode(v->octets, v->n_octets, &got, NULL) == WP_OK, v->name);
}

/* Counts of invalid.txt classifications, for the combined-stream test. */
static wp_decoder_stats invalid_expected;
static wp_octet invalid_stream[4096];
static size_t invalid_stream_len;

static void invalid_vector(const vector *v)
{
    wp_frame got;
    wp_decoder d;
    wp_decoder_stats stats;
    int r;
    int expected = 0;
    const char *kind = v->type_or_error;
    static const wp_octet good[] = {0x04, 0x01, 0x05, 0x0b, 0x01, 0x01, 0x01, 0x01, 0x01,
                                    0x01, 0x03, 0x1f, 0x2f, 0x00}; /* rig_heartbeat_zero */
    size_t i;

    if (strcmp(kind, "oversize") == 0) {
        expected = WP_ERR_OVERSIZE;
        invalid_expected.oversize++;
    } else if (strcmp(kind, "cobs") == 0) {
        expected = WP_ERR_COBS;
        invalid_expected.cobs_errors++;
    } else if (strcmp(kind, "runt") == 0) {
        expected = WP_ERR_RUNT;
        invalid_expected.runts++;
    } else if (strcmp(kind, "crc") == 0) {
        expected = WP_ERR_CRC;
        invalid_expected.crc_errors++;
    } else if (strcmp(kind, "version_mismatch") == 0) {
        expected = WP_ERR_VERSION_MISMATCH;
        invalid_expected.version_mismatch++;
    } else if (strcmp(kind, "unknown_type") == 0) {
        expected = WP_ERR_UNKNOWN_TYPE;
        invalid_expected.unknown_type++;
    } else if (strcmp(kind, "bad_length") == 0) {
        expected = WP_ERR_BAD_LENGTH;
        invalid_expected.bad_length++;
    }
    CHECKN(expected != 0, v->name);
    CHECKN(v->n_octets > 0u && v->octets[v->n_octets - 1u] == 0u, v->name);

    r = wp_decode_frame(v->octets, v->n_octets, &got);
    CHECKN(r == expected, v->name);
    CHECKN(strcmp(wp_result_name(r), kind) == 0, v->name);

    /* Streaming: rejected with that class, counted once, and in sync for the next frame. */
    r = stream_decode(v->octets, v->n_octets, &got, &stats);
    CHECKN(r == expected, v->name);
    CHECKN(wp_stats_errors(&stats) == 1u && stats.frames == 0u && wp_stats_delimiters(&stats) == 1u, v->name);
    wp_decoder_init(&d);
    for (i = 0; i < v->n_octets; i++) {
        (void)wp_decoder_feed(&d, v->octets[i], NULL);
    }
    r = WP_PENDING;
    for (i = 0; i < sizeof good / sizeof good[0]; i++) {
        int ri = wp_decoder_feed(&d, good[i], &got);
        if (ri != WP_PENDING) {
            r = ri;
        }
    }
    CHECKN(r == WP_OK && got.msg_type == WP_MSG_RIG_HEARTBEAT && got.seq == 11u, v->name);
    CHECKN(d.stats.frames == 1u && wp_stats_errors(&d.stats) == 1u, v->name);

    for (i = 0; i < v->n_octets && invalid_stream_len < sizeof invalid_stream / sizeof invalid_stream[0]; i++) {
        invalid_stream[invalid_stream_len++] = v->octets[i];
    }
}

static void test_vectors(const char *dir)
{
    int n;
    size_t i;
    wp_decoder d;

    n = for_each_vector(dir, "vectors.txt", 4, exact_vector);
    CHECK(n >= 11);
    printf("  vectors.txt: %d vectors\n", n);
    for (i = 0; i < 11u; i++) {
        CHECKN(types_seen[i] > 0u, wp_msg_type_name(ALL_TYPES[i]));
    }
    n = for_each_vector(dir, "lenient.txt", 4, lenient_vector);
    CHECK(n >= 1);
    printf("  lenient.txt: %d vectors\n", n);
    n = for_each_vector(dir, "invalid.txt", 3, invalid_vector);
    CHECK(n >= 7);
    printf("  invalid.txt: %d vectors\n", n);

    /* All invalid frames back to back in one stream: each counter gets its share. */
    wp_decoder_init(&d);
    wp_decoder_push(&d, invalid_stream, invalid_stream_len, NULL, NULL);
    CHECK(d.stats.oversize == invalid_expected.oversize);
    CHECK(d.stats.cobs_errors == invalid_expected.cobs_errors);
    CHECK(d.stats.runts == invalid_expected.runts);
    CHECK(d.stats.crc_errors == invalid_expected.crc_errors);
    CHECK(d.stats.version_mismatch == invalid_expected.version_mismatch);
    CHECK(d.stats.unknown_type == invalid_expected.unknown_type);
    CHECK(d.stats.bad_length == invalid_expected.bad_length);
    CHECK(d.stats.frames == 0u && d.stats.empty == 0u);
    CHECK(wp_stats_delimiters(&d.stats) == (wp_counter)n);
    CHECK(d.stats.bytes == (wp_counter)invalid_stream_len);
}

/* ------------------------------------------------------------------------- */
/* CRC                                                                       */
/* ------------------------------------------------------------------------- */

/* SPEC.md section 3's bitwise reference, written out again independently of wp_crc.c. */
static uint_least16_t ref_crc_update(uint_least16_t crc, const wp_octet *data, size_t len)
{
    uint_least32_t c = crc;
    size_t i;
    int k;
    for (i = 0; i < len; i++) {
        c ^= (uint_least32_t)(data[i] & 0xFFu) << 8;
        for (k = 0; k < 8; k++) {
            c = (c & 0x8000u) ? ((c << 1) ^ 0x1021u) : (c << 1);
            c &= 0xFFFFu;
        }
    }
    return (uint_least16_t)c;
}

#ifdef WP_CRC16_HOOK
/* Stand-in for a hardware CRC unit (see hook_config.h). */
static unsigned long hook_calls;

uint_least16_t test_crc_hook(uint_least16_t crc, const uint_least16_t *data, size_t len)
{
    hook_calls++;
    return ref_crc_update(crc, data, len);
}
#endif

static void test_crc(void)
{
    wp_octet check[9];
    wp_octet data[300];
    size_t i;
    size_t cut;

    printf("  CRC variant: %s\n", wp_crc16_variant());
    CHECK(ascii_octets("123456789", check) == 9u);
    CHECK(wp_crc16(check, 9) == 0x29B1u);
    CHECK(wp_crc16_update_sw(WP_CRC16_INIT, check, 9) == 0x29B1u);
    CHECK(wp_crc16_self_test() == 1);
    CHECK(wp_crc16(check, 0) == 0xFFFFu);
    /* Incremental == one shot, at every split point. */
    for (cut = 0; cut <= 9u; cut++) {
        CHECK(wp_crc16_update(wp_crc16(check, cut), check + cut, 9u - cut) == 0x29B1u);
    }
    /* The selected software variant equals the bitwise reference on random data. */
    for (i = 0; i < 300u; i++) {
        data[i] = rnd_octet();
    }
    for (cut = 0; cut <= 300u; cut += 7u) {
        CHECK(wp_crc16_update_sw(WP_CRC16_INIT, data, cut) == ref_crc_update(WP_CRC16_INIT, data, cut));
        CHECK(wp_crc16(data, cut) == ref_crc_update(WP_CRC16_INIT, data, cut));
    }
    /* SPEC.md section 18: CRC of sensor_typical's octets 0..23 is 0x4BD1. */
    {
        static const wp_octet raw[24] = {0x01, 0x04, 0x0a, 0x00, 0x00, 0x00, 0x40, 0xe2, 0x01, 0x00, 0x0f, 0x04,
                                         0xf6, 0xff, 0x24, 0xfa, 0xe8, 0xf4, 0x07, 0x3f, 0x10, 0x27, 0x00, 0x00};
        CHECK(wp_crc16(raw, 24) == 0x4BD1u);
    }
    /* Only the low 8 bits of each word count (C28x: one octet per 16-bit word). */
    if ((wp_octet)0x1FFu != (wp_octet)0xFFu) {
        wp_octet dirty[9];
        for (i = 0; i < 9u; i++) {
            dirty[i] = (wp_octet)(check[i] | 0xA500u);
        }
        CHECK(wp_crc16(dirty, 9) == 0x29B1u);
        CHECK(wp_crc16_update_sw(WP_CRC16_INIT, dirty, 9) == 0x29B1u);
    }
#ifdef WP_CRC16_HOOK
    {
        unsigned long before = hook_calls;
        CHECK(strcmp(wp_crc16_variant(), "hook") == 0);
        (void)wp_crc16(check, 9);
        CHECK(hook_calls == before + 1u);
    }
#endif
}

/* ------------------------------------------------------------------------- */
/* COBS                                                                      */
/* ------------------------------------------------------------------------- */

static int cobs_case(const wp_octet *raw, size_t raw_len, const wp_octet *enc, size_t enc_len)
{
    wp_octet out[700];
    wp_octet back[700];
    size_t n;
    size_t m = 0;
    int ok;
    n = wp_cobs_encode(raw, raw_len, out, sizeof out / sizeof out[0]);
    ok = n == enc_len && memcmp(out, enc, n * sizeof out[0]) == 0;
    ok = ok && wp_cobs_decode(out, n, back, &m) == WP_OK && m == raw_len &&
         (raw_len == 0u || memcmp(back, raw, raw_len * sizeof back[0]) == 0);
    /* too small a buffer: 0, never an overrun */
    ok = ok && wp_cobs_encode(raw, raw_len, out, enc_len - 1u) == 0u;
    return ok;
}

static void test_cobs(void)
{
    static const wp_octet z[3] = {0, 0, 0};
    static const wp_octet e_empty[1] = {0x01};
    static const wp_octet e_z1[2] = {0x01, 0x01};
    static const wp_octet e_z2[3] = {0x01, 0x01, 0x01};
    static const wp_octet spec_raw[7] = {0x01, 0x04, 0x0a, 0x00, 0x00, 0x00, 0x40};
    static const wp_octet spec_enc[8] = {0x04, 0x01, 0x04, 0x0a, 0x01, 0x01, 0x02, 0x40};
    static const wp_octet mid_raw[4] = {0x11, 0x22, 0x00, 0x33};
    static const wp_octet mid_enc[5] = {0x03, 0x11, 0x22, 0x02, 0x33};
    static const wp_octet end_raw[2] = {0x11, 0x00};
    static const wp_octet end_enc[3] = {0x02, 0x11, 0x01};
    wp_octet big[600];
    wp_octet big_enc[700];
    wp_octet out[700];
    size_t i;
    size_t n;
    size_t round;

    CHECK(cobs_case(z, 0, e_empty, 1));
    CHECK(cobs_case(z, 1, e_z1, 2));
    CHECK(cobs_case(z, 2, e_z2, 3));
    CHECK(cobs_case(spec_raw, 7, spec_enc, 8));
    CHECK(cobs_case(mid_raw, 4, mid_enc, 5));
    CHECK(cobs_case(end_raw, 2, end_enc, 3));

    /* Long blocks (the 0xFF rule; never in this protocol's frames, but the code is general). */
    for (i = 0; i < 600u; i++) {
        big[i] = (wp_octet)(1u + i % 255u);
    }
    /* 253 non-zero octets: code 0xFE */
    big_enc[0] = 0xFE;
    memcpy(big_enc + 1, big, 253 * sizeof big[0]);
    CHECK(cobs_case(big, 253, big_enc, 254));
    /* 254: one full block, code 0xFF, no trailing empty block (as corncobs) */
    big_enc[0] = 0xFF;
    memcpy(big_enc + 1, big, 254 * sizeof big[0]);
    CHECK(cobs_case(big, 254, big_enc, 255));
    /* 255: full block, then a block of one */
    big_enc[255] = 0x02;
    big_enc[256] = big[254];
    CHECK(cobs_case(big, 255, big_enc, 257));
    /* 254 then a zero: full block, then an empty block for the zero, then the empty last block */
    {
        wp_octet raw[255];
        memcpy(raw, big, 254 * sizeof big[0]);
        raw[254] = 0;
        big_enc[255] = 0x01;
        big_enc[256] = 0x01;
        CHECK(cobs_case(raw, 255, big_enc, 257));
    }

    /* Round trips of random data with zeros, and the worst-case length bound. */
    for (round = 0; round < 2000u; round++) {
        size_t len = rnd_below(600);
        size_t m = 0;
        unsigned int zero_odds = 1u + rnd_below(40);
        for (i = 0; i < len; i++) {
            big[i] = rnd_below(zero_odds) == 0u ? 0u : (wp_octet)(1u + rnd_below(255));
        }
        n = wp_cobs_encode(big, len, out, sizeof out / sizeof out[0]);
        CHECK(n > 0u && n + 1u <= wp_cobs_max_encoded_len(len));
        for (i = 0; i < n; i++) {
            if (!nonzero_octet(out[i])) {
                break;
            }
        }
        CHECK(i == n);
        CHECK(wp_cobs_decode(out, n, out, &m) == WP_OK && m == len); /* in place */
        CHECK(len == 0u || memcmp(out, big, len * sizeof out[0]) == 0);
    }

    /* Invalid COBS */
    {
        static const wp_octet past_end[3] = {0x05, 0x11, 0x22};
        static const wp_octet zero_code[3] = {0x02, 0x11, 0x00};
        static const wp_octet ff_short[3] = {0xFF, 0x11, 0x22};
        static const wp_octet one[1] = {0x01};
        static const wp_octet ok_tail[3] = {0x02, 0x11, 0x01};
        wp_octet dec[8];
        size_t m = 99;
        CHECK(wp_cobs_decode(past_end, 3, dec, &m) == WP_ERR_COBS);
        CHECK(wp_cobs_decode(zero_code, 3, dec, &m) == WP_ERR_COBS);
        CHECK(wp_cobs_decode(ff_short, 3, dec, &m) == WP_ERR_COBS);
        CHECK(wp_cobs_decode(one, 0, dec, &m) == WP_OK && m == 0u);
        CHECK(wp_cobs_decode(one, 1, dec, &m) == WP_OK && m == 0u);
        CHECK(wp_cobs_decode(ok_tail, 3, dec, &m) == WP_OK && m == 2u && dec[0] == 0x11u && dec[1] == 0u);
    }
    CHECK(wp_cobs_max_encoded_len(0) == 2u);
    CHECK(wp_cobs_max_encoded_len(34) == 36u);
    CHECK(wp_cobs_max_encoded_len(254) == 256u);
    CHECK(wp_cobs_max_encoded_len(255) == 258u);
}

/* ------------------------------------------------------------------------- */
/* Messages and frames                                                       */
/* ------------------------------------------------------------------------- */

/* A frame of the given type with random field values (Configure: random mask, values only where masked). */
static void random_frame(unsigned int type, wp_frame *f)
{
    size_t i;
    memset(f, 0, sizeof *f);
    f->version = (uint_least8_t)WP_PROTOCOL_VERSION;
    f->msg_type = (uint_least8_t)type;
    f->seq = rnd();
    switch (type) {
    case WP_MSG_HELLO:
        f->msg.hello.protocol_version = (uint_least8_t)(rnd() & 0xFFu);
        f->msg.hello.sample_rate_hz = rnd();
        f->msg.hello.encoder_counts_per_rev = rnd();
        f->msg.hello.gyro_nrad_s_per_lsb = rnd();
        f->msg.hello.accel_nm_s2_per_lsb = rnd();
        if (rnd_below(2)) {
            f->version = (uint_least8_t)(rnd() & 0xFFu); /* frozen: any version decodes */
        }
        break;
    case WP_MSG_CONFIGURE: {
        wp_configure *m = &f->msg.configure;
        m->field_mask = (uint_least16_t)(rnd() & WP_CFG_KNOWN);
        if (m->field_mask & WP_CFG_HFMC_ENABLED) {
            m->hfmc_enabled = (uint_least8_t)(rnd() & 1u);
        }
        if (m->field_mask & WP_CFG_OBSERVER) {
            m->observer = (uint_least8_t)(rnd() & 0xFFu);
        }
        if (m->field_mask & WP_CFG_H_GAIN) {
            m->h_gain_urad_per_ns = as_i32(rnd());
        }
        if (m->field_mask & WP_CFG_DEAD_ZONE) {
            m->dead_zone_lower_mn = rnd();
            m->dead_zone_upper_mn = rnd();
        }
        if (m->field_mask & WP_CFG_OBSERVER_POLE) {
            m->observer_pole_mrad_s = as_i32(rnd());
        }
        break;
    }
    case WP_MSG_COMMAND:
        f->msg.command.kind = (uint_least8_t)(rnd() & 0xFFu);
        f->msg.command.watchdog_ms = (uint_least16_t)(rnd() & 0xFFFFu);
        break;
    case WP_MSG_SENSOR_FRAME:
        f->msg.sensor_frame.encoder_left = as_i32(rnd());
        f->msg.sensor_frame.encoder_right = as_i32(rnd());
        f->msg.sensor_frame.gyro = as_i16(rnd());
        f->msg.sensor_frame.accel_x = as_i16(rnd());
        f->msg.sensor_frame.accel_z = as_i16(rnd());
        f->msg.sensor_frame.rig_tick_us = rnd();
        break;
    case WP_MSG_RIG_HEARTBEAT:
        f->msg.rig_heartbeat.uptime_ms = rnd();
        break;
    case WP_MSG_HELLO_ACK:
        f->msg.hello_ack.protocol_version = (uint_least8_t)(rnd() & 0xFFu);
        f->msg.hello_ack.status = (uint_least8_t)(rnd() & 0xFFu);
        for (i = 0; i < WP_FIRMWARE_NAME_LEN; i++) {
            f->msg.hello_ack.firmware_name[i] = (wp_octet)(0x20u + rnd_below(0x5F));
        }
        f->msg.hello_ack.firmware_major = (uint_least8_t)(rnd() & 0xFFu);
        f->msg.hello_ack.firmware_minor = (uint_least8_t)(rnd() & 0xFFu);
        f->msg.hello_ack.firmware_patch = (uint_least16_t)(rnd() & 0xFFFFu);
        f->msg.hello_ack.capabilities = rnd();
        break;
    case WP_MSG_CONFIGURE_ACK:
        f->msg.configure_ack.applied_mask = (uint_least16_t)(rnd() & 0xFFFFu);
        break;
    case WP_MSG_CONFIGURE_REFUSED:
        f->msg.configure_refused.reason = (uint_least8_t)(rnd() & 0xFFu);
        f->msg.configure_refused.field = (uint_least8_t)(rnd() & 0xFFu);
        break;
    case WP_MSG_ACTUATOR_FRAME:
        f->msg.actuator_frame.motor_left_mv = as_i16(rnd());
        f->msg.actuator_frame.motor_right_mv = as_i16(rnd());
        f->msg.actuator_frame.fd_hat_mn = as_i32(rnd());
        f->msg.actuator_frame.theta_hat_urad = as_i32(rnd());
        f->msg.actuator_frame.phi_ref_urad = as_i32(rnd());
        f->msg.actuator_frame.status = (uint_least16_t)(rnd() & 0xFFFFu);
        break;
    case WP_MSG_FAULT:
        f->msg.fault.code = (uint_least8_t)(rnd() & 0xFFu);
        f->msg.fault.detail = rnd();
        break;
    case WP_MSG_DUT_HEARTBEAT:
        f->msg.dut_heartbeat.uptime_ms = rnd();
        f->msg.dut_heartbeat.status = (uint_least16_t)(rnd() & 0xFFFFu);
        break;
    default:
        break;
    }
}

static void test_sizes(void)
{
    size_t i;
    size_t max_payload = 0;
    CHECK(wp_wire_len_for_payload(WP_MAX_PAYLOAD_LEN) == WP_MAX_FRAME_LEN);
    CHECK(WP_MAX_RAW_LEN == WP_HEADER_LEN + WP_MAX_PAYLOAD_LEN + WP_CRC_LEN);
    CHECK(WP_MAX_ENCODED_LEN + 1u == WP_MAX_FRAME_LEN);
    for (i = 0; i < 11u; i++) {
        unsigned int t = ALL_TYPES[i];
        CHECK(wp_payload_len(t) > 0u);
        CHECK(wp_wire_len(t) == wp_payload_len(t) + 10u);
        CHECK(wp_is_frozen(t) == (t == WP_MSG_HELLO || t == WP_MSG_HELLO_ACK));
        if (wp_payload_len(t) > max_payload) {
            max_payload = wp_payload_len(t);
        }
    }
    CHECK(max_payload == WP_MAX_PAYLOAD_LEN);
    CHECK(wp_wire_len(WP_MSG_SENSOR_FRAME) == WP_SENSOR_FRAME_WIRE_LEN);
    CHECK(wp_wire_len(WP_MSG_ACTUATOR_FRAME) == WP_ACTUATOR_FRAME_WIRE_LEN);
    CHECK(wp_wire_len(WP_MSG_HELLO_ACK) == WP_HELLO_ACK_WIRE_LEN);
    CHECK(wp_wire_len(WP_MSG_CONFIGURE_ACK) == WP_CONFIGURE_ACK_WIRE_LEN);
    CHECK(wp_wire_len(WP_MSG_FAULT) == WP_FAULT_WIRE_LEN);
    CHECK(wp_wire_len(WP_MSG_CONFIGURE) == WP_CONFIGURE_WIRE_LEN);
    CHECK(wp_wire_len(WP_MSG_COMMAND) == WP_COMMAND_WIRE_LEN);
    CHECK(wp_payload_len(0x00) == 0u && wp_payload_len(0x06) == 0u && wp_payload_len(0x80) == 0u &&
          wp_payload_len(0x87) == 0u && wp_payload_len(0xFF) == 0u && wp_payload_len(0x101) == 0u);
    CHECK(wp_msg_type_name(0x42) == NULL);
    CHECK(strcmp(wp_result_name(WP_ERR_BAD_LENGTH), "bad_length") == 0);
}

static void test_frames(void)
{
    size_t round;
    wp_frame f;
    wp_frame g;
    wp_octet wire[WP_MAX_FRAME_LEN];
    wp_octet raw[WP_MAX_RAW_LEN];
    size_t n;
    size_t i;

    /* Random round trips of every type. */
    for (round = 0; round < 5000u; round++) {
        unsigned int type = ALL_TYPES[round % 11u];
        random_frame(type, &f);
        n = wp_encode(&f, wire, WP_MAX_FRAME_LEN);
        CHECK(n == wp_wire_len(type));
        CHECK(wire[n - 1u] == 0u);
        for (i = 0; i + 1u < n; i++) {
            if (!nonzero_octet(wire[i])) {
                break;
            }
        }
        CHECK(i + 1u == n);
        memset(&g, 0, sizeof g);
        CHECK(wp_decode_frame(wire, n, &g) == WP_OK);
        CHECK(frames_equal(&f, &g));
        CHECK(wp_encode(&f, wire, n - 1u) == 0u); /* buffer one short */
    }

    /* Undefined type: nothing encoded. */
    memset(&f, 0, sizeof f);
    f.version = 1;
    f.msg_type = 0x42;
    CHECK(wp_encode(&f, wire, WP_MAX_FRAME_LEN) == 0u);
    CHECK(wp_encode_msg(0x104, 0, &f.msg, wire, WP_MAX_FRAME_LEN) == 0u);

    /* Configure canonical form: pack sends unmasked values and reserved mask bits as 0. */
    memset(&f, 0, sizeof f);
    f.version = 1;
    f.msg_type = WP_MSG_CONFIGURE;
    f.msg.configure.field_mask = (uint_least16_t)(WP_CFG_H_GAIN | 0x8000u);
    f.msg.configure.hfmc_enabled = 7;
    f.msg.configure.observer = 2;
    f.msg.configure.h_gain_urad_per_ns = -250000;
    f.msg.configure.dead_zone_lower_mn = 1;
    f.msg.configure.dead_zone_upper_mn = 2;
    f.msg.configure.observer_pole_mrad_s = -3;
    wp_pack_configure(&f.msg.configure, raw);
    CHECK(raw[0] == 0x04u && raw[1] == 0u && raw[2] == 0u && raw[3] == 0u);
    CHECK(raw[4] == 0x70u && raw[5] == 0x2Fu && raw[6] == 0xFCu && raw[7] == 0xFFu);
    for (i = 8; i < 20u; i++) {
        CHECK(raw[i] == 0u);
    }
    /* ... and unpack drops them: a non-zero hfmc_enabled octet reads as 1. */
    raw[0] = 0x1F;
    raw[1] = 0x80;
    raw[2] = 0x05;
    raw[3] = 0x01;
    memset(&g, 0, sizeof g);
    wp_unpack_configure(raw, &g.msg.configure);
    CHECK(g.msg.configure.field_mask == 0x1Fu && g.msg.configure.hfmc_enabled == 1u && g.msg.configure.observer == 1u);
    raw[0] = 0x00;
    raw[1] = 0x00;
    for (i = 2; i < 20u; i++) {
        raw[i] = 0x77;
    }
    wp_unpack_configure(raw, &g.msg.configure);
    CHECK(g.msg.configure.field_mask == 0u && g.msg.configure.hfmc_enabled == 0u && g.msg.configure.observer == 0u &&
          g.msg.configure.h_gain_urad_per_ns == 0 && g.msg.configure.dead_zone_lower_mn == 0u &&
          g.msg.configure.dead_zone_upper_mn == 0u && g.msg.configure.observer_pole_mrad_s == 0);

    /* Hello reserved octet is sent as 0 and ignored. */
    random_frame(WP_MSG_HELLO, &f);
    wp_pack_hello(&f.msg.hello, raw);
    CHECK(raw[1] == 0u);
    raw[1] = 0x5A;
    wp_unpack_hello(raw, &g.msg.hello);
    g.msg_type = WP_MSG_HELLO;
    g.version = f.version;
    g.seq = f.seq;
    CHECK(frames_equal(&f, &g));

    /* decode_frame edge cases (as the Rust decode_frame). */
    {
        static const wp_octet zero[1] = {0};
        wp_octet two[2u * WP_MAX_FRAME_LEN];
        random_frame(WP_MSG_RIG_HEARTBEAT, &f);
        n = wp_encode(&f, wire, WP_MAX_FRAME_LEN);
        CHECK(wp_decode_frame(wire, 0, &g) == WP_ERR_RUNT);
        CHECK(wp_decode_frame(zero, 1, &g) == WP_ERR_RUNT);
        memcpy(two, wire, n * sizeof wire[0]);
        memcpy(two + n, wire, n * sizeof wire[0]);
        CHECK(wp_decode_frame(two, 2u * n, &g) == WP_ERR_COBS);
        CHECK(wp_decode_frame(two, 2u * n - 1u, &g) == WP_ERR_COBS);
    }
    /* Wire octets carrying upper bits (a raw 16-bit register read) decode as their low 8 bits. */
    if ((wp_octet)0x1FFu != (wp_octet)0xFFu) {
        random_frame(WP_MSG_SENSOR_FRAME, &f);
        n = wp_encode(&f, wire, WP_MAX_FRAME_LEN);
        for (i = 0; i + 1u < n; i++) {
            wire[i] = (wp_octet)(wire[i] | 0x8000u);
        }
        memset(&g, 0, sizeof g);
        CHECK(wp_decode_frame(wire, n, &g) == WP_OK && frames_equal(&f, &g));
    }
}

/* ------------------------------------------------------------------------- */
/* Streaming decoder                                                         */
/* ------------------------------------------------------------------------- */

typedef struct {
    int results[512];
    wp_frame frames[512];
    size_t n;
} collected;

static void collect(void *ctx, int result, const wp_frame *frame)
{
    collected *c = (collected *)ctx;
    if (c->n < 512u) {
        c->results[c->n] = result;
        if (frame != NULL) {
            c->frames[c->n] = *frame;
        } else {
            memset(&c->frames[c->n], 0, sizeof c->frames[c->n]);
        }
        c->n++;
    }
}

static int stats_equal(const wp_decoder_stats *a, const wp_decoder_stats *b)
{
    return a->bytes == b->bytes && a->frames == b->frames && a->empty == b->empty && a->oversize == b->oversize &&
           a->cobs_errors == b->cobs_errors && a->runts == b->runts && a->crc_errors == b->crc_errors &&
           a->version_mismatch == b->version_mismatch && a->unknown_type == b->unknown_type &&
           a->bad_length == b->bad_length;
}

static collected c_feed;
static collected c_push;

static void test_decoder(void)
{
    static wp_octet stream[8192];
    static wp_frame sent[256];
    size_t n_sent = 0;
    size_t len = 0;
    size_t i;
    size_t round;
    wp_decoder d;
    wp_decoder e;
    wp_frame f;
    wp_octet wire[WP_MAX_FRAME_LEN];
    size_t n;

    /* Many frames back to back, with empty chunks between, fed octet by octet. */
    stream[len++] = 0; /* the flush a sender emits first */
    for (i = 0; i < 200u; i++) {
        random_frame(ALL_TYPES[i % 11u], &sent[n_sent]);
        n = wp_encode(&sent[n_sent], stream + len, WP_MAX_FRAME_LEN);
        CHECK(n > 0u);
        len += n;
        n_sent++;
        if (i % 7u == 0u) {
            stream[len++] = 0;
        }
    }
    wp_decoder_init(&d);
    c_feed.n = 0;
    for (i = 0; i < len; i++) {
        int r = wp_decoder_feed(&d, stream[i], &f);
        if (r != WP_PENDING) {
            collect(&c_feed, r, r == WP_OK ? &f : NULL);
        }
    }
    CHECK(c_feed.n == n_sent);
    for (i = 0; i < c_feed.n && i < n_sent; i++) {
        CHECK(c_feed.results[i] == WP_OK && frames_equal(&c_feed.frames[i], &sent[i]));
    }
    CHECK(d.stats.frames == n_sent && wp_stats_errors(&d.stats) == 0u);
    CHECK(d.stats.empty == 1u + (200u + 6u) / 7u);
    CHECK(d.stats.bytes == len);
    CHECK(wp_decoder_pending(&d) == 0u);

    /* The same stream in random chunks through push: identical results and counters. */
    for (round = 0; round < 20u; round++) {
        size_t pos = 0;
        wp_decoder_init(&e);
        c_push.n = 0;
        while (pos < len) {
            size_t chunk = rnd_below(50);
            if (chunk > len - pos) {
                chunk = len - pos;
            }
            wp_decoder_push(&e, stream + pos, chunk, collect, &c_push);
            pos += chunk;
        }
        CHECK(c_push.n == c_feed.n);
        for (i = 0; i < c_push.n && i < c_feed.n; i++) {
            CHECK(c_push.results[i] == c_feed.results[i] && frames_equal(&c_push.frames[i], &c_feed.frames[i]));
        }
        CHECK(stats_equal(&e.stats, &d.stats));
    }

    /* Garbage + resync: any junk before a 0x00 costs one counted chunk, then frames flow. */
    for (round = 0; round < 500u; round++) {
        size_t junk = 1u + rnd_below(80);
        int r = WP_PENDING;
        int last = WP_PENDING;
        wp_decoder_init(&d);
        for (i = 0; i < junk; i++) {
            r = wp_decoder_feed(&d, (wp_octet)(1u + rnd_below(255)), &f);
            CHECK(r == WP_PENDING);
        }
        r = wp_decoder_feed(&d, 0, &f);
        CHECK(r < 0);
        CHECK(wp_stats_errors(&d.stats) == 1u);
        if (junk > WP_DECODER_CAPACITY) {
            CHECK(r == WP_ERR_OVERSIZE);
        }
        random_frame(ALL_TYPES[round % 11u], &sent[0]);
        n = wp_encode(&sent[0], wire, WP_MAX_FRAME_LEN);
        for (i = 0; i < n; i++) {
            r = wp_decoder_feed(&d, wire[i], &f);
            if (r != WP_PENDING) {
                last = r;
            }
        }
        CHECK(last == WP_OK && frames_equal(&f, &sent[0]));
        CHECK(wp_stats_delimiters(&d.stats) == 2u && d.stats.frames == 1u);
    }

    /* Oversize then resync (the Rust decoder's test): the frame glued to the garbage is lost, the next is not. */
    {
        wp_octet junk[40];
        collected *c = &c_push;
        for (i = 0; i < 40u; i++) {
            junk[i] = 0x55;
        }
        wp_decoder_init(&d);
        c->n = 0;
        wp_decoder_push(&d, junk, 40, collect, c);
        CHECK(wp_decoder_pending(&d) == 0u); /* the run did not fit: dropped whole, as in Rust */
        random_frame(WP_MSG_RIG_HEARTBEAT, &f);
        n = wp_encode(&f, wire, WP_MAX_FRAME_LEN);
        wp_decoder_push(&d, wire, n, collect, c);
        CHECK(c->n == 1u && c->results[0] == WP_ERR_OVERSIZE && d.stats.oversize == 1u);
        wp_decoder_push(&d, wire, n, collect, c);
        CHECK(c->n == 2u && c->results[1] == WP_OK && frames_equal(&c->frames[1], &f));
        CHECK(wp_stats_delimiters(&d.stats) == 2u);
        /* Octet by octet, the accumulator fills up to its capacity before overflowing. */
        wp_decoder_init(&d);
        for (i = 0; i < 40u; i++) {
            (void)wp_decoder_feed(&d, junk[i], NULL);
        }
        CHECK(wp_decoder_pending(&d) == WP_DECODER_CAPACITY && d.overflow);
        CHECK(wp_decoder_feed(&d, 0, NULL) == WP_ERR_OVERSIZE && wp_decoder_pending(&d) == 0u);
    }

    /* Exactly the capacity is not oversize: a HelloAck is 35 octets before its delimiter. */
    random_frame(WP_MSG_HELLO_ACK, &sent[0]);
    n = wp_encode(&sent[0], wire, WP_MAX_FRAME_LEN);
    CHECK(n - 1u == WP_MAX_ENCODED_LEN);
    CHECK(stream_decode(wire, n, &f, NULL) == WP_OK && frames_equal(&f, &sent[0]));
    /* One more octet is. */
    {
        wp_octet longer[WP_MAX_FRAME_LEN + 1u];
        memcpy(longer, wire, (n - 1u) * sizeof wire[0]);
        longer[n - 1u] = 0x01;
        longer[n] = 0;
        CHECK(stream_decode(longer, n + 1u, &f, NULL) == WP_ERR_OVERSIZE);
        CHECK(wp_decode_frame(longer, n + 1u, &f) == WP_ERR_OVERSIZE);
    }

    /* Empty chunks are not errors; reset_stats and clear. */
    {
        static const wp_octet zeros[3] = {0, 0, 0};
        wp_decoder_init(&d);
        CHECK(wp_decoder_feed(&d, 0, NULL) == WP_PENDING);
        wp_decoder_push(&d, zeros, 3, collect, &c_push);
        CHECK(d.stats.empty == 4u && wp_stats_errors(&d.stats) == 0u && d.stats.bytes == 4u);
        (void)wp_decoder_feed(&d, 0x42, NULL);
        CHECK(wp_decoder_pending(&d) == 1u);
        wp_decoder_reset_stats(&d);
        CHECK(d.stats.bytes == 0u && d.stats.empty == 0u && wp_decoder_pending(&d) == 1u);
        wp_decoder_clear(&d);
        CHECK(wp_decoder_pending(&d) == 0u);
        CHECK(wp_decoder_feed(&d, 0, NULL) == WP_PENDING && d.stats.empty == 1u);
    }

    /* Random octet soup: the counter invariant holds and push == feed. */
    for (round = 0; round < 200u; round++) {
        size_t soup = rnd_below(2000);
        size_t pos = 0;
        wp_counter zeros = 0;
        len = 0;
        while (len < soup) {
            unsigned int what = rnd_below(4);
            if (what == 0u) {
                random_frame(ALL_TYPES[rnd_below(11)], &f);
                if (rnd_below(3) == 0u) {
                    f.version = (uint_least8_t)(rnd() & 0xFFu);
                }
                n = wp_encode(&f, stream + len, WP_MAX_FRAME_LEN);
                if (rnd_below(2) == 0u && n > 1u) {
                    size_t at = rnd_below((unsigned int)(n - 1u));
                    stream[len + at] = (wp_octet)(stream[len + at] ^ (1u << rnd_below(8)));
                }
                len += n;
            } else if (what == 1u) {
                stream[len++] = 0;
            } else {
                stream[len++] = rnd_octet();
            }
        }
        for (i = 0; i < len; i++) {
            zeros += stream[i] == 0u ? 1u : 0u;
        }
        wp_decoder_init(&d);
        wp_decoder_init(&e);
        c_feed.n = 0;
        c_push.n = 0;
        for (i = 0; i < len; i++) {
            int r = wp_decoder_feed(&d, stream[i], &f);
            if (r != WP_PENDING) {
                collect(&c_feed, r, r == WP_OK ? &f : NULL);
            }
        }
        while (pos < len) {
            size_t chunk = 1u + rnd_below(40);
            if (chunk > len - pos) {
                chunk = len - pos;
            }
            wp_decoder_push(&e, stream + pos, chunk, collect, &c_push);
            pos += chunk;
        }
        CHECK(wp_stats_delimiters(&d.stats) == zeros);
        CHECK(d.stats.bytes == len);
        CHECK(stats_equal(&d.stats, &e.stats));
        CHECK(c_feed.n == c_push.n);
        for (i = 0; i < c_feed.n && i < c_push.n; i++) {
            CHECK(c_feed.results[i] == c_push.results[i]);
            if (c_feed.results[i] == WP_OK) {
                CHECK(frames_equal(&c_feed.frames[i], &c_push.frames[i]));
            }
        }
    }

    /* Octets with upper bits set (raw SCIRXBUF reads) are taken as their low 8 bits. */
    if ((wp_octet)0x1FFu != (wp_octet)0xFFu) {
        int last = WP_PENDING;
        random_frame(WP_MSG_COMMAND, &sent[0]);
        n = wp_encode(&sent[0], wire, WP_MAX_FRAME_LEN);
        wp_decoder_init(&d);
        for (i = 0; i < n; i++) {
            int r = wp_decoder_feed(&d, (wp_octet)(wire[i] | 0xC000u), &f);
            if (r != WP_PENDING) {
                last = r;
            }
        }
        CHECK(last == WP_OK && frames_equal(&f, &sent[0]));
    }
}

/* ------------------------------------------------------------------------- */
/* Link budget: SPEC.md section 14's table                                   */
/* ------------------------------------------------------------------------- */

static void test_budget(void)
{
    CHECK(WP_CONTROL_RIG_TO_DUT_OCTETS == 28u && WP_CONTROL_DUT_TO_RIG_OCTETS == 28u);
    CHECK(wp_required_bps(1000, 28) == 280000u);
    CHECK(wp_required_bps(10000, 28) == 2800000u);
    CHECK(!wp_control_loop_fits(230400, 1000) && wp_control_loop_margin_bps(230400, 1000) == -49600);
    CHECK(wp_control_loop_fits(446429, 1000) && wp_control_loop_margin_bps(446429, 1000) == 166429);
    CHECK(wp_control_loop_fits(460800, 1000) && wp_control_loop_margin_bps(460800, 1000) == 180800);
    CHECK(wp_control_loop_fits(921600, 2000) && wp_control_loop_margin_bps(921600, 2000) == 361600);
    CHECK(wp_control_loop_fits(3000000, 10000) && wp_control_loop_margin_bps(3000000, 10000) == 200000);
    CHECK(wp_control_loop_fits(3125000, 10000) && wp_control_loop_margin_bps(3125000, 10000) == 325000);
    CHECK(!wp_control_loop_fits(2000000, 10000) && !wp_control_loop_fits(921600, 10000));
    /* Rust budget tests: directions are independent. */
    CHECK(wp_link_fits(460800, 1000, 40) && !wp_link_fits(460800, 1000, 47));
    CHECK(wp_link_fits(280000, 1000, 28) && !wp_link_fits(279999, 1000, 28));
    CHECK(!wp_link_fits(0, 1000, 28) && wp_link_fits(0, 1000, 0));
    CHECK(wp_required_bps(UINT32_C(0xFFFFFFFF), 0xFFFFu) == (uint_least64_t)0xFFFFu * 10u * UINT32_C(0xFFFFFFFF));
    CHECK(wp_margin_bps(0, UINT32_C(0xFFFFFFFF), 0xFFFFu) == -(int_least64_t)(0xFFFFu * 10ull * 0xFFFFFFFFull));
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: %s VECTOR_DIR\n", argv[0]);
        return 2;
    }
    printf("wiprig C protocol tests (octet type %u bits wide, counters %u bits, CRC %s)\n",
           (unsigned int)(sizeof(wp_octet) * CHAR_BIT), (unsigned int)(sizeof(wp_counter) * CHAR_BIT), wp_crc16_variant());
    test_vectors(argv[1]);
    test_crc();
    test_cobs();
    test_sizes();
    test_frames();
    test_decoder();
    test_budget();
    printf("  %lu checks, %lu failed\n", checks, failures);
    if (failures != 0u) {
        printf("FAILED\n");
        return 1;
    }
    printf("ok\n");
    return 0;
}
