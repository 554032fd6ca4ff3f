/*
 * CRC-16/IBM-3740 (a.k.a. CRC-16/CCITT-FALSE): poly 0x1021, init 0xFFFF,
 * MSB first (no reflection), xorout 0, check value 0x29B1. SPEC.md section 3.
 *
 * Three software variants, chosen at compile time:
 *   default         256-entry table (256 words of flash on the C28x), one
 *                   lookup per octet
 *   WP_CRC_NIBBLE   16-entry table, two lookups per octet
 *   WP_CRC_BITWISE  no table, eight shift/xor steps per octet (SPEC.md's
 *                   reference loop); fast enough for 1 kHz on the F2808
 *
 * Hardware hook: define WP_CRC16_HOOK(crc, data, len) as an expression that
 * continues the CRC `crc` over `len` octets at `data` (each the low 8 bits of
 * a wp_octet) and yields the new 16-bit CRC, e.g.
 *     -D'WP_CRC16_HOOK(c, d, n)=board_crc16(c, d, n)'
 * wp_crc16_update then calls it; wp_crc16_update_sw stays available as the
 * software reference. NOTE: SPEC.md section 15 says the TMS320F2808 (F280x)
 * has no VCU, so on the F2808 there is no CRC unit to plug in and the table,
 * nibble or bitwise path is what runs. On a device with a VCU (F2806x,
 * F2837x, F28004x, ...) its CRC16 instructions for polynomial 0x1021 may be
 * used with the CRC register preloaded with 0xFFFF, but any hardware CRC MUST
 * be verified against the check value 0x29B1 (wp_crc16_self_test) and the
 * golden vectors (test/test_proto.c) before it is relied on: bit order and
 * data-size configuration differ between VCU variants.
 */
#include "wiprig_proto.h"

#if defined(WP_CRC_BITWISE) && defined(WP_CRC_NIBBLE)
#error "define at most one of WP_CRC_BITWISE and WP_CRC_NIBBLE"
#endif

#if defined(WP_CRC_BITWISE)

uint_least16_t wp_crc16_update_sw(uint_least16_t crc, const wp_octet *data, size_t len)
{
    size_t i;
    unsigned int k;
    uint_least16_t c = (uint_least16_t)(crc & 0xFFFFu);
    for (i = 0; i < len; i++) {
        c = (uint_least16_t)(c ^ ((data[i] & 0xFFu) << 8));
        for (k = 0; k < 8u; k++) {
            if (c & 0x8000u) {
                c = (uint_least16_t)((((unsigned int)c << 1) ^ 0x1021u) & 0xFFFFu);
            } else {
                c = (uint_least16_t)(((unsigned int)c << 1) & 0xFFFFu);
            }
        }
    }
    return c;
}

#define WP_CRC_SW_NAME "bitwise"

#elif defined(WP_CRC_NIBBLE)

/* crc of the 4-bit value n placed in the top nibble: NIBBLE[n] = f(n << 12). */
static const uint_least16_t NIBBLE[16] = {
    0x0000u, 0x1021u, 0x2042u, 0x3063u, 0x4084u, 0x50A5u, 0x60C6u, 0x70E7u,
    0x8108u, 0x9129u, 0xA14Au, 0xB16Bu, 0xC18Cu, 0xD1ADu, 0xE1CEu, 0xF1EFu,
};

uint_least16_t wp_crc16_update_sw(uint_least16_t crc, const wp_octet *data, size_t len)
{
    size_t i;
    uint_least16_t c = (uint_least16_t)(crc & 0xFFFFu);
    for (i = 0; i < len; i++) {
        unsigned int b = data[i] & 0xFFu;
        c = (uint_least16_t)((((unsigned int)c << 4) & 0xFFF0u) ^ NIBBLE[((c >> 12) ^ (b >> 4)) & 0x0Fu]);
        c = (uint_least16_t)((((unsigned int)c << 4) & 0xFFF0u) ^ NIBBLE[((c >> 12) ^ b) & 0x0Fu]);
    }
    return c;
}

#define WP_CRC_SW_NAME "nibble"

#else

/* TABLE[n] = CRC register after shifting the octet n through a zero register. */
static const uint_least16_t TABLE[256] = {
    0x0000u, 0x1021u, 0x2042u, 0x3063u, 0x4084u, 0x50A5u, 0x60C6u, 0x70E7u,
    0x8108u, 0x9129u, 0xA14Au, 0xB16Bu, 0xC18Cu, 0xD1ADu, 0xE1CEu, 0xF1EFu,
    0x1231u, 0x0210u, 0x3273u, 0x2252u, 0x52B5u, 0x4294u, 0x72F7u, 0x62D6u,
    0x9339u, 0x8318u, 0xB37Bu, 0xA35Au, 0xD3BDu, 0xC39Cu, 0xF3FFu, 0xE3DEu,
    0x2462u, 0x3443u, 0x0420u, 0x1401u, 0x64E6u, 0x74C7u, 0x44A4u, 0x5485u,
    0xA56Au, 0xB54Bu, 0x8528u, 0x9509u, 0xE5EEu, 0xF5CFu, 0xC5ACu, 0xD58Du,
    0x3653u, 0x2672u, 0x1611u, 0x0630u, 0x76D7u, 0x66F6u, 0x5695u, 0x46B4u,
    0xB75Bu, 0xA77Au, 0x9719u, 0x8738u, 0xF7DFu, 0xE7FEu, 0xD79Du, 0xC7BCu,
    0x48C4u, 0x58E5u, 0x6886u, 0x78A7u, 0x0840u, 0x1861u, 0x2802u, 0x3823u,
    0xC9CCu, 0xD9EDu, 0xE98Eu, 0xF9AFu, 0x8948u, 0x9969u, 0xA90Au, 0xB92Bu,
    0x5AF5u, 0x4AD4u, 0x7AB7u, 0x6A96u, 0x1A71u, 0x0A50u, 0x3A33u, 0x2A12u,
    0xDBFDu, 0xCBDCu, 0xFBBFu, 0xEB9Eu, 0x9B79u, 0x8B58u, 0xBB3Bu, 0xAB1Au,
    0x6CA6u, 0x7C87u, 0x4CE4u, 0x5CC5u, 0x2C22u, 0x3C03u, 0x0C60u, 0x1C41u,
    0xEDAEu, 0xFD8Fu, 0xCDECu, 0xDDCDu, 0xAD2Au, 0xBD0Bu, 0x8D68u, 0x9D49u,
    0x7E97u, 0x6EB6u, 0x5ED5u, 0x4EF4u, 0x3E13u, 0x2E32u, 0x1E51u, 0x0E70u,
    0xFF9Fu, 0xEFBEu, 0xDFDDu, 0xCFFCu, 0xBF1Bu, 0xAF3Au, 0x9F59u, 0x8F78u,
    0x9188u, 0x81A9u, 0xB1CAu, 0xA1EBu, 0xD10Cu, 0xC12Du, 0xF14Eu, 0xE16Fu,
    0x1080u, 0x00A1u, 0x30C2u, 0x20E3u, 0x5004u, 0x4025u, 0x7046u, 0x6067u,
    0x83B9u, 0x9398u, 0xA3FBu, 0xB3DAu, 0xC33Du, 0xD31Cu, 0xE37Fu, 0xF35Eu,
    0x02B1u, 0x1290u, 0x22F3u, 0x32D2u, 0x4235u, 0x5214u, 0x6277u, 0x7256u,
    0xB5EAu, 0xA5CBu, 0x95A8u, 0x8589u, 0xF56Eu, 0xE54Fu, 0xD52Cu, 0xC50Du,
    0x34E2u, 0x24C3u, 0x14A0u, 0x0481u, 0x7466u, 0x6447u, 0x5424u, 0x4405u,
    0xA7DBu, 0xB7FAu, 0x8799u, 0x97B8u, 0xE75Fu, 0xF77Eu, 0xC71Du, 0xD73Cu,
    0x26D3u, 0x36F2u, 0x0691u, 0x16B0u, 0x6657u, 0x7676u, 0x4615u, 0x5634u,
    0xD94Cu, 0xC96Du, 0xF90Eu, 0xE92Fu, 0x99C8u, 0x89E9u, 0xB98Au, 0xA9ABu,
    0x5844u, 0x4865u, 0x7806u, 0x6827u, 0x18C0u, 0x08E1u, 0x3882u, 0x28A3u,
    0xCB7Du, 0xDB5Cu, 0xEB3Fu, 0xFB1Eu, 0x8BF9u, 0x9BD8u, 0xABBBu, 0xBB9Au,
    0x4A75u, 0x5A54u, 0x6A37u, 0x7A16u, 0x0AF1u, 0x1AD0u, 0x2AB3u, 0x3A92u,
    0xFD2Eu, 0xED0Fu, 0xDD6Cu, 0xCD4Du, 0xBDAAu, 0xAD8Bu, 0x9DE8u, 0x8DC9u,
    0x7C26u, 0x6C07u, 0x5C64u, 0x4C45u, 0x3CA2u, 0x2C83u, 0x1CE0u, 0x0CC1u,
    0xEF1Fu, 0xFF3Eu, 0xCF5Du, 0xDF7Cu, 0xAF9Bu, 0xBFBAu, 0x8FD9u, 0x9FF8u,
    0x6E17u, 0x7E36u, 0x4E55u, 0x5E74u, 0x2E93u, 0x3EB2u, 0x0ED1u, 0x1EF0u,
};

uint_least16_t wp_crc16_update_sw(uint_least16_t crc, const wp_octet *data, size_t len)
{
    size_t i;
    uint_least16_t c = (uint_least16_t)(crc & 0xFFFFu);
    for (i = 0; i < len; i++) {
        unsigned int idx = ((c >> 8) ^ data[i]) & 0xFFu;
        c = (uint_least16_t)((((unsigned int)c << 8) & 0xFF00u) ^ TABLE[idx]);
    }
    return c;
}

#define WP_CRC_SW_NAME "table"

#endif

uint_least16_t wp_crc16_update(uint_least16_t crc, const wp_octet *data, size_t len)
{
#if defined(WP_CRC16_HOOK)
    return (uint_least16_t)(WP_CRC16_HOOK(crc, data, len) & 0xFFFFu);
#else
    return wp_crc16_update_sw(crc, data, len);
#endif
}

uint_least16_t wp_crc16(const wp_octet *data, size_t len)
{
    return wp_crc16_update(WP_CRC16_INIT, data, len);
}

int wp_crc16_self_test(void)
{
    /* ASCII "123456789", one octet per element (no string literal: char may be 16 bits wide). */
    static const wp_octet check[9] = {0x31u, 0x32u, 0x33u, 0x34u, 0x35u, 0x36u, 0x37u, 0x38u, 0x39u};
    return wp_crc16(check, 9u) == WP_CRC16_CHECK;
}

const char *wp_crc16_variant(void)
{
#if defined(WP_CRC16_HOOK)
    return "hook";
#else
    return WP_CRC_SW_NAME;
#endif
}
