/*
 * wfw_loop.h: the firmware's main loop on top of the HAL: octets -> streaming decoder ->
 * session -> encoded replies -> UART, and the 1 ms housekeeping (firmware/src/serial.rs).
 */
#ifndef WFW_LOOP_H
#define WFW_LOOP_H

#include "wfw_session.h"

#ifdef __cplusplus
extern "C" {
#endif

enum { WFW_END_PORT_CLOSED = 0, WFW_END_STOPPED = 1, WFW_END_ERROR = 2 };

typedef struct {
    int end;
    uint_least32_t frames_in;
    uint_least32_t frames_out;
    wp_decoder_stats decoder;
} wfw_loop_summary;

/** Runs the session until the port closes, a stop is requested or an I/O error occurs. */
void wfw_loop_run(wfw_session *s, wfw_loop_summary *summary);

#ifdef __cplusplus
}
#endif

#endif /* WFW_LOOP_H */
