/*
 * aeb_e2e.h - end-to-end protection of the bus contract (no I/O).
 *
 * The same scheme as aeb_hil/dbc/codec.py: CRC-8 SAE J1850 (AUTOSAR Crc_CalculateCRC8: polynomial
 * 0x1D, initial value 0xFF, final XOR 0xFF) over the data ID (the 11-bit frame ID as two
 * bytes, little endian) followed by payload bytes 1..7; the CRC is signal Checksum (byte 0).
 * AliveCounter (low nibble of byte 1) is +1 mod 16 per transmission. On receive, per frame
 * ID: delta 1 = OK, 2..max_delta = OK_SOME_LOST (fresh, gap counted), 0 = REPEATED (not
 * fresh, last counter kept), anything else = WRONG_SEQUENCE (not fresh, the next frame in
 * sequence is fresh again). The first frame after reset is INITIAL (fresh).
 */
#ifndef AEB_E2E_H
#define AEB_E2E_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define AEB_E2E_COUNTER_MODULO 16u

typedef enum {
    AEB_E2E_OK = 0,
    AEB_E2E_INITIAL,
    AEB_E2E_OK_SOME_LOST,
    AEB_E2E_REPEATED,
    AEB_E2E_WRONG_SEQUENCE,
    AEB_E2E_BAD_CRC,
    AEB_E2E_BAD_LENGTH,
    AEB_E2E_BAD_VALUE,
    AEB_E2E_STATUS_COUNT
} aeb_e2e_status_t;

/* Receive-side counter state of one frame ID. */
typedef struct {
    bool seen;
    uint8_t last_counter;
} aeb_e2e_rx_t;

/* CRC-8 SAE J1850 of `len` bytes; crc8("123456789") == 0x4B. */
uint8_t aeb_crc8_sae_j1850(const uint8_t *data, size_t len);

/* Checksum of an E2E frame: CRC over the data ID (frame_id, 2 bytes LE) and data[1..len-1]. */
uint8_t aeb_e2e_checksum(uint32_t frame_id, const uint8_t *data, size_t len);

/* Counter check of one received frame (its CRC already checked); *gap = frames lost. */
aeb_e2e_status_t aeb_e2e_check_counter(aeb_e2e_rx_t *rx, uint8_t counter, unsigned max_delta,
                                       unsigned *gap);

bool aeb_e2e_status_fresh(aeb_e2e_status_t status);
const char *aeb_e2e_status_name(aeb_e2e_status_t status); /* aeb_hil/dbc/codec.py E2EStatus values */

#endif /* AEB_E2E_H */
