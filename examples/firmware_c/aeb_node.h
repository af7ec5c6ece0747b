/*
 * aeb_node.h - the firmware's bus shell, still without I/O: frames in, frames out.
 *
 * aeb_node_on_frame() only decodes (cantools-generated unpack), checks E2E and value ranges,
 * and stores the latest value with its receive time; aeb_node_tick() builds the inputs
 * snapshot (stale after AEB_TIMEOUT_CYCLES of the DBC period), runs aeb_logic_step() and packs
 * the frames due (cantools-generated pack + E2E counter and checksum). Times are integer
 * microseconds of whatever clock the caller uses (CLOCK_MONOTONIC, or candump log time).
 */
#ifndef AEB_NODE_H
#define AEB_NODE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "aeb_e2e.h"
#include "aeb_logic.h"

#define AEB_NODE_MAX_TX 2 /* frames one tick can send: AEB_BrakeRequest (+ AEB_Status) */

typedef struct {
    uint32_t id; /* 11-bit standard identifier */
    uint8_t len;
    uint8_t data[8];
} aeb_frame_t;

typedef struct {
    bool has; /* a fresh frame was stored */
    int64_t rx_us;
    aeb_e2e_rx_t e2e;
    /* decoded physical values (which ones are used depends on the message) */
    bool flag;    /* SpeedValid / ObjValid */
    double value; /* VehicleSpeed / LongAccel */
    aeb_radar_object_t object;
} aeb_rx_slot_t;

typedef struct {
    uint64_t rx_frames;      /* every frame handed to aeb_node_on_frame */
    uint64_t rx_used;        /* stored as fresh */
    uint64_t rx_ignored;     /* IDs this firmware does not read */
    uint64_t rx_rejected[AEB_E2E_STATUS_COUNT];
    uint64_t rx_counter_gaps;
    uint64_t ticks;
    uint64_t tx_frames;
} aeb_node_stats_t;

#define AEB_NODE_RX_COUNT 14 /* ESC_VehicleSpeed, ACU_IMU, 12 radar object slots */

typedef struct {
    aeb_state_t logic;
    aeb_rx_slot_t rx[AEB_NODE_RX_COUNT];
    bool e2e_error_seen;
    int64_t last_e2e_error_us;
    bool ticked;
    int64_t last_tick_us;
    int64_t first_tick_us;
    bool inputs_seen; /* an input frame has been stored (the start-up is over) */
    uint8_t tx_counter_brake;
    uint8_t tx_counter_status;
    aeb_inputs_t inputs;   /* last snapshot (diagnostics) */
    aeb_outputs_t outputs; /* last outputs (diagnostics) */
    aeb_node_stats_t stats;
} aeb_node_t;

void aeb_node_init(aeb_node_t *node);

/* Period of the tick = GenMsgCycleTime of AEB_BrakeRequest, in microseconds. */
int64_t aeb_node_tick_period_us(void);

/* Decode and store one received frame (no logic runs here). */
void aeb_node_on_frame(aeb_node_t *node, const aeb_frame_t *frame, int64_t now_us);

/* Run the logic once at now_us; writes the frames due into out[], returns their number. */
size_t aeb_node_tick(aeb_node_t *node, int64_t now_us, aeb_frame_t out[AEB_NODE_MAX_TX]);

#endif /* AEB_NODE_H */
