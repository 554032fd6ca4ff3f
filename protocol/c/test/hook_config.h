/*
 * Configuration header of the "hook" test build (WP_CONFIG_HEADER): routes
 * wp_crc16_update through test_crc_hook (in test_proto.c), standing in for a
 * hardware CRC unit, to check that the hook is wired and that a hooked build
 * still passes every vector. A real board's wp_config.h looks the same, with
 * its CRC driver in place of test_crc_hook.
 */
#ifndef WP_TEST_HOOK_CONFIG_H
#define WP_TEST_HOOK_CONFIG_H

#include <stddef.h>
#include <stdint.h>

uint_least16_t test_crc_hook(uint_least16_t crc, const uint_least16_t *data, size_t len);
#define WP_CRC16_HOOK(crc, data, len) test_crc_hook((crc), (data), (len))

#endif
