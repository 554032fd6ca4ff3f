/*
 * Consistent Overhead Byte Stuffing, zero as the special value, as in the
 * corncobs crate the Rust reference uses (SPEC.md section 4). General: also
 * handles blocks of 254+ octets (code 0xFF), which this protocol's frames
 * never have.
 */
#include "wiprig_proto.h"

/* Longest block a code octet can announce (code 0xFF = 254 octets, no zero follows). */
#define WP_COBS_MAX_RUN 254u

size_t wp_cobs_max_encoded_len(size_t raw_len)
{
    size_t overhead = (raw_len == 0u) ? 1u : (raw_len + 253u) / 254u;
    return raw_len + overhead + 1u;
}

size_t wp_cobs_encode(const wp_octet *in, size_t len, wp_octet *out, size_t cap)
{
    size_t code_pos = 0; /* where the current block's code octet goes */
    size_t o = 1;        /* next output position */
    size_t run = 0;      /* octets in the current block */
    size_t i;

    if (cap == 0u) {
        return 0;
    }
    for (i = 0; i < len; i++) {
        unsigned int b = in[i] & 0xFFu;
        if (run == WP_COBS_MAX_RUN) {
            /* The previous block is full: code 0xFF (no zero implied). The
             * next block is only opened when another octet follows, so a full
             * block at the end gets no extra empty block (as in corncobs). */
            out[code_pos] = (wp_octet)0xFFu;
            if (o >= cap) {
                return 0;
            }
            code_pos = o;
            o++;
            run = 0;
        }
        if (b == 0u) {
            out[code_pos] = (wp_octet)((run + 1u) & 0xFFu);
            if (o >= cap) {
                return 0;
            }
            code_pos = o;
            o++;
            run = 0;
        } else {
            if (o >= cap) {
                return 0;
            }
            out[o] = (wp_octet)b;
            o++;
            run++;
        }
    }
    out[code_pos] = (wp_octet)((run + 1u) & 0xFFu); /* 254 + 1 = 0xFF for a full last block */
    return o;
}

int wp_cobs_decode(const wp_octet *in, size_t len, wp_octet *out, size_t *out_len)
{
    size_t i = 0; /* input position */
    size_t o = 0; /* output position; o <= i always, so in == out works */
    int zero_pending = 0;

    while (i < len) {
        size_t n = (size_t)(in[i] & 0xFFu);
        size_t k;
        if (n == 0u) {
            /* A 0x00 is never part of a frame body. */
            return WP_ERR_COBS;
        }
        n -= 1u;
        i++;
        if (n > len - i) {
            return WP_ERR_COBS;
        }
        if (zero_pending) {
            out[o] = 0;
            o++;
        }
        for (k = 0; k < n; k++) {
            out[o] = (wp_octet)(in[i] & 0xFFu);
            o++;
            i++;
        }
        /* A block shorter than the maximum ends with an implied zero, unless it is the last. */
        zero_pending = (n != WP_COBS_MAX_RUN);
    }
    *out_len = o;
    return WP_OK;
}
