/*
 * wfw_loop.c: the main loop (the C twin of firmware/src/serial.rs). Portable: the HAL does the
 * I/O. On the DSP the same loop runs from main() with the SCI HAL; an RX-interrupt build would
 * feed wp_decoder_feed() from the ISR instead and keep only the poll and the TX drain here.
 */
#include "wfw_loop.h"
#include "wfw_hal.h"

/* Housekeeping period (watchdog and heartbeat resolution), as serial.rs POLL_PERIOD. */
#define POLL_PERIOD_US 1000u
#define RX_CHUNK 512u

static int flush(wfw_outbox *out, wfw_loop_summary *sum)
{
    int rc = 0;
    if (out->len > 0u) {
        rc = wfw_hal_uart_write(out->buf, out->len);
        sum->frames_out += out->frames;
    }
    out->len = 0;
    out->frames = 0;
    return rc;
}

void wfw_loop_run(wfw_session *s, wfw_loop_summary *sum)
{
    static wp_decoder dec;
    static wfw_outbox out;
    static wp_octet rx[RX_CHUNK];
    static const wp_octet flush_octet[1] = {0u};
    uint64_t last_poll;
    sum->end = WFW_END_PORT_CLOSED;
    sum->frames_in = 0;
    sum->frames_out = 0;
    wp_decoder_init(&dec);
    out.len = 0;
    out.frames = 0;
    out.dropped = 0;
    /* SPEC 2: one 0x00 after opening the port flushes a receiver holding partial garbage. */
    if (wfw_hal_uart_write(flush_octet, 1u) == WFW_HAL_CLOSED) {
        sum->decoder = dec.stats;
        return;
    }
    last_poll = wfw_hal_tick_us();
    for (;;) {
        long n;
        uint64_t now;
        int rc = 0;
        if (wfw_hal_stop_requested()) {
            sum->end = WFW_END_STOPPED;
            break;
        }
        n = wfw_hal_uart_read(rx, RX_CHUNK, POLL_PERIOD_US);
        if (n == WFW_HAL_CLOSED) {
            sum->end = WFW_END_PORT_CLOSED;
            break;
        }
        if (n < 0) {
            sum->end = WFW_END_ERROR;
            break;
        }
        now = wfw_hal_tick_us();
        if (n > 0) {
            long i;
            for (i = 0; i < n; i++) {
                wp_frame f;
                if (wp_decoder_feed(&dec, rx[i], &f) == WP_OK) {
                    sum->frames_in++;
                    wfw_session_on_frame(s, &f, now, &out);
                    /* Replies of one read go out together, unless the outbox fills up. */
                    if (WFW_OUTBOX_CAP - out.len < 2u * WP_MAX_FRAME_LEN) {
                        rc = flush(&out, sum);
                        if (rc != 0) {
                            break;
                        }
                    }
                }
            }
        }
        if (rc == 0 && now - last_poll >= POLL_PERIOD_US) {
            last_poll = now;
            wfw_session_poll(s, now, &out);
        }
        if (rc == 0) {
            rc = flush(&out, sum);
        }
        if (rc == WFW_HAL_CLOSED) {
            sum->end = WFW_END_PORT_CLOSED;
            break;
        }
        if (rc != 0) {
            sum->end = WFW_END_ERROR;
            break;
        }
    }
    sum->decoder = dec.stats;
}
