/*
 * Streaming decoder (SPEC.md section 13), the counterpart of the Rust
 * wiprig_protocol::Decoder with its default 35-octet accumulator.
 *
 * State: one accumulator of WP_DECODER_CAPACITY octets, its fill and an
 * overflow flag. Octets are accumulated up to the next 0x00; the chunk is then
 * COBS-decoded in place and classified. A chunk that outgrows the accumulator
 * sets the overflow flag: further octets are dropped until the 0x00, which
 * ends it as "oversize". So every error costs at most the frame it hits, and
 * the decoder is in sync again at the next delimiter, without timers.
 *
 * Both wp_decoder_feed (one octet) and wp_decoder_push (a run) append whole
 * runs between delimiters exactly like the Rust decoder's feed / push, so the
 * counters, the results and even wp_decoder_pending agree with Rust for the
 * same octets in the same chunking. (During an overflowing chunk, pending is
 * the fill reached before the run that overflowed, as in Rust.)
 */
#include "wiprig_proto.h"

void wp_decoder_init(wp_decoder *d)
{
    wp_decoder_clear(d);
    wp_decoder_reset_stats(d);
}

void wp_decoder_clear(wp_decoder *d)
{
    d->len = 0;
    d->overflow = 0;
}

void wp_decoder_reset_stats(wp_decoder *d)
{
    d->stats.bytes = 0;
    d->stats.frames = 0;
    d->stats.empty = 0;
    d->stats.oversize = 0;
    d->stats.cobs_errors = 0;
    d->stats.runts = 0;
    d->stats.crc_errors = 0;
    d->stats.version_mismatch = 0;
    d->stats.unknown_type = 0;
    d->stats.bad_length = 0;
}

size_t wp_decoder_pending(const wp_decoder *d)
{
    return d->len;
}

wp_counter wp_stats_errors(const wp_decoder_stats *s)
{
    return (wp_counter)(s->oversize + s->cobs_errors + s->runts + s->crc_errors + s->version_mismatch +
                        s->unknown_type + s->bad_length);
}

wp_counter wp_stats_delimiters(const wp_decoder_stats *s)
{
    return (wp_counter)(s->frames + wp_stats_errors(s) + s->empty);
}

/* Appends a run of non-zero octets; a run that does not fit sets the overflow flag. */
static void append(wp_decoder *d, const wp_octet *run, size_t n)
{
    size_t i;
    if (d->overflow || n == 0u) {
        return;
    }
    if (n > (size_t)WP_DECODER_CAPACITY - d->len) {
        d->overflow = 1;
        return;
    }
    for (i = 0; i < n; i++) {
        d->buf[d->len + i] = (wp_octet)(run[i] & 0xFFu);
    }
    d->len += n;
}

static void count(wp_decoder_stats *s, int result)
{
    switch (result) {
    case WP_OK: s->frames++; break;
    case WP_ERR_OVERSIZE: s->oversize++; break;
    case WP_ERR_COBS: s->cobs_errors++; break;
    case WP_ERR_RUNT: s->runts++; break;
    case WP_ERR_CRC: s->crc_errors++; break;
    case WP_ERR_VERSION_MISMATCH: s->version_mismatch++; break;
    case WP_ERR_UNKNOWN_TYPE: s->unknown_type++; break;
    default: s->bad_length++; break; /* WP_ERR_BAD_LENGTH, the only one left */
    }
}

/* A 0x00 arrived: classifies the chunk into *out. WP_PENDING for an empty chunk. */
static int end_chunk(wp_decoder *d, wp_frame *out)
{
    int result;
    if (d->overflow) {
        result = WP_ERR_OVERSIZE;
    } else if (d->len == 0u) {
        d->stats.empty++;
        return WP_PENDING;
    } else {
        size_t raw_len = 0;
        result = wp_cobs_decode(d->buf, d->len, d->buf, &raw_len);
        if (result == WP_OK) {
            result = wp_decode_raw(d->buf, raw_len, out);
        }
    }
    wp_decoder_clear(d);
    count(&d->stats, result);
    return result;
}

/* Only reached on a delimiter, so the scratch frame costs no stack on the other octets. */
static int end_chunk_discard(wp_decoder *d)
{
    wp_frame scratch;
    return end_chunk(d, &scratch);
}

int wp_decoder_feed(wp_decoder *d, wp_octet octet, wp_frame *out)
{
    wp_octet b = (wp_octet)(octet & 0xFFu);
    d->stats.bytes++;
    if (b != 0u) {
        append(d, &b, 1u);
        return WP_PENDING;
    }
    return out != NULL ? end_chunk(d, out) : end_chunk_discard(d);
}

void wp_decoder_push(wp_decoder *d, const wp_octet *data, size_t len, wp_decoder_fn fn, void *ctx)
{
    wp_frame frame;
    size_t i = 0;
    d->stats.bytes = (wp_counter)(d->stats.bytes + len);
    while (i < len) {
        size_t start = i;
        while (i < len && (data[i] & 0xFFu) != 0u) {
            i++;
        }
        append(d, data + start, i - start);
        if (i < len) {
            int result;
            i++; /* the delimiter */
            result = end_chunk(d, &frame);
            if (result != WP_PENDING && fn != NULL) {
                fn(ctx, result, result == WP_OK ? &frame : NULL);
            }
        }
    }
}
