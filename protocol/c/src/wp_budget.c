/*
 * Link budget (SPEC.md section 14), integer arithmetic only (the F2808 has no
 * FPU): each direction of the full-duplex UART on its own, wire octets
 * (COBS overhead and delimiter included), 10 bits per octet.
 *
 *     required_bps = octets_per_cycle * 10 * loop_rate_hz
 *     fits         = required_bps <= baud
 *     margin_bps   = baud - required_bps
 *
 * With a 16-bit octet count and a 32-bit rate the product stays below 2^52,
 * so neither the unsigned nor the signed 64-bit arithmetic can overflow.
 */
#include "wiprig_proto.h"

uint_least64_t wp_required_bps(uint_least32_t loop_rate_hz, uint_least16_t octets_per_cycle)
{
    return (uint_least64_t)octets_per_cycle * WP_UART_BITS_PER_OCTET * (uint_least64_t)loop_rate_hz;
}

int_least64_t wp_margin_bps(uint_least32_t baud, uint_least32_t loop_rate_hz, uint_least16_t octets_per_cycle)
{
    return (int_least64_t)baud - (int_least64_t)wp_required_bps(loop_rate_hz, octets_per_cycle);
}

int wp_link_fits(uint_least32_t baud, uint_least32_t loop_rate_hz, uint_least16_t octets_per_cycle)
{
    return wp_required_bps(loop_rate_hz, octets_per_cycle) <= (uint_least64_t)baud;
}

int_least64_t wp_control_loop_margin_bps(uint_least32_t baud, uint_least32_t loop_rate_hz)
{
    int_least64_t up = wp_margin_bps(baud, loop_rate_hz, WP_CONTROL_RIG_TO_DUT_OCTETS);
    int_least64_t down = wp_margin_bps(baud, loop_rate_hz, WP_CONTROL_DUT_TO_RIG_OCTETS);
    return up <= down ? up : down;
}

int wp_control_loop_fits(uint_least32_t baud, uint_least32_t loop_rate_hz)
{
    return wp_link_fits(baud, loop_rate_hz, WP_CONTROL_RIG_TO_DUT_OCTETS) &&
           wp_link_fits(baud, loop_rate_hz, WP_CONTROL_DUT_TO_RIG_OCTETS);
}
