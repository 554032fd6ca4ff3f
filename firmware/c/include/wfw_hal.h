/*
 * wfw_hal.h: the thin hardware interface the portable core needs: UART octets in and out, a
 * microsecond tick. The host build implements it on a POSIX serial device or PTY
 * (hal/host_posix.c); a TMS320F2808 build implements it on SCI-A with its 16-level FIFOs and
 * CPU timer 0 (docs/tms320-bring-up.md). Functions are bound at link time: no function
 * pointers, no allocation.
 */
#ifndef WFW_HAL_H
#define WFW_HAL_H

#include <stddef.h>
#include <stdint.h>
#include "wiprig_proto.h"

#ifdef __cplusplus
extern "C" {
#endif

#define WFW_HAL_CLOSED (-1)
#define WFW_HAL_ERROR (-2)

/**
 * Reads up to cap received octets into buf (one octet per wp_octet, low 8 bits), waiting at
 * most timeout_us for the first. Returns the count (0 on timeout), WFW_HAL_CLOSED when the
 * port is gone (EOF, or EIO on a PTY whose other side closed), WFW_HAL_ERROR otherwise.
 */
long wfw_hal_uart_read(wp_octet *buf, size_t cap, uint_least32_t timeout_us);
/** Writes len octets (blocking until queued). 0, WFW_HAL_CLOSED or WFW_HAL_ERROR. */
int wfw_hal_uart_write(const wp_octet *buf, size_t len);
/** Monotonic time in microseconds since an arbitrary origin. */
uint64_t wfw_hal_tick_us(void);
/** Non-zero when the firmware should stop (a signal on a host; never on the DSP). */
int wfw_hal_stop_requested(void);

#ifdef __cplusplus
}
#endif

#endif /* WFW_HAL_H */
