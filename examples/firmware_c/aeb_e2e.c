/* aeb_e2e.c - CRC-8 SAE J1850 and alive-counter check (see aeb_e2e.h). No I/O. */
#include "aeb_e2e.h"

static uint8_t crc8_update(uint8_t crc, uint8_t byte)
{
    crc ^= byte;
    for (int bit = 0; bit < 8; ++bit) {
        unsigned shifted = (unsigned)crc << 1;
        crc = (uint8_t)((crc & 0x80u) ? (shifted ^ 0x1Du) : shifted);
    }
    return crc;
}

uint8_t aeb_crc8_sae_j1850(const uint8_t *data, size_t len)
{
    uint8_t crc = 0xFFu;
    for (size_t i = 0; i < len; ++i) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

uint8_t aeb_e2e_checksum(uint32_t frame_id, const uint8_t *data, size_t len)
{
    uint8_t crc = 0xFFu;
    crc = crc8_update(crc, (uint8_t)(frame_id & 0xFFu));
    crc = crc8_update(crc, (uint8_t)((frame_id >> 8) & 0xFFu));
    for (size_t i = 1; i < len; ++i) {
        crc = crc8_update(crc, data[i]);
    }
    return (uint8_t)(crc ^ 0xFFu);
}

aeb_e2e_status_t aeb_e2e_check_counter(aeb_e2e_rx_t *rx, uint8_t counter, unsigned max_delta,
                                       unsigned *gap)
{
    *gap = 0;
    counter = (uint8_t)(counter % AEB_E2E_COUNTER_MODULO);
    if (!rx->seen) {
        rx->seen = true;
        rx->last_counter = counter;
        return AEB_E2E_INITIAL;
    }
    unsigned delta = (counter + AEB_E2E_COUNTER_MODULO - rx->last_counter) % AEB_E2E_COUNTER_MODULO;
    if (delta == 0u) {
        return AEB_E2E_REPEATED; /* last counter kept */
    }
    rx->last_counter = counter;
    if (delta == 1u) {
        return AEB_E2E_OK;
    }
    if (delta <= max_delta) {
        *gap = delta - 1u;
        return AEB_E2E_OK_SOME_LOST;
    }
    return AEB_E2E_WRONG_SEQUENCE;
}

bool aeb_e2e_status_fresh(aeb_e2e_status_t status)
{
    return status == AEB_E2E_OK || status == AEB_E2E_INITIAL || status == AEB_E2E_OK_SOME_LOST;
}

const char *aeb_e2e_status_name(aeb_e2e_status_t status)
{
    switch (status) {
    case AEB_E2E_OK: return "ok";
    case AEB_E2E_INITIAL: return "initial";
    case AEB_E2E_OK_SOME_LOST: return "ok-some-lost";
    case AEB_E2E_REPEATED: return "repeated";
    case AEB_E2E_WRONG_SEQUENCE: return "wrong-sequence";
    case AEB_E2E_BAD_CRC: return "bad-crc";
    case AEB_E2E_BAD_LENGTH: return "bad-length";
    case AEB_E2E_BAD_VALUE: return "bad-value";
    case AEB_E2E_STATUS_COUNT: break;
    }
    return "?";
}
