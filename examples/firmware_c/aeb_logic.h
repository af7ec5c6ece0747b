/*
 * aeb_logic.h - commercial radar AEB logic, pure: no I/O, no clock, no globals.
 *
 * One call per 10 ms tick: aeb_logic_step(state, inputs, dt) -> outputs.
 *   activation criteria -> crossing-point TTC per radar object (paper eq. 5.7-5.11, min over
 *   objects) -> trigger (brake TTC < 1.5 s, warning TTC < 2.5 s) -> velocity-staged braking
 *   state machine -> feed-forward brake pedal command.
 * Enumerated outputs carry the VAL_ values of aeb_hil/dbc/vehicle.dbc (generated *_CHOICE macros).
 * Calibration: aeb_config.h. Units: SI, in every name.
 */
#ifndef AEB_LOGIC_H
#define AEB_LOGIC_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define AEB_MAX_OBJECTS 12 /* 3 radars x 4 object slots (RadarF/L/R_Obj0..3) */

/* One radar object in the ego frame: origin at the ego front-bumper centre, x forward, y left;
 * position of the nearest reflection point, velocity relative to the ego (object - ego). */
typedef struct {
    double dx_m;
    double dy_m;
    double vx_rel_mps;
    double vy_rel_mps;
} aeb_radar_object_t;

typedef struct {
    bool speed_ok;        /* ego speed fresh, E2E-valid and SpeedValid */
    double ego_speed_mps; /* read only when speed_ok */
    bool radar_ok;        /* at least one radar sensor delivers fresh frames (degraded: flag) */
    size_t n_objects;     /* fresh slots with ObjValid = 1 */
    aeb_radar_object_t objects[AEB_MAX_OBJECTS];
    uint8_t fault_flags;  /* FaultFlags bits found by the bus shell (stale inputs, E2E) */
} aeb_inputs_t;

typedef struct {
    uint8_t mode;           /* AebState choice: STANDBY, WARNING, BRAKING, HOLD or FAULT */
    double brake_time_s;    /* time since braking started */
    double start_speed_mps; /* ego speed when braking started (stage if FROM_START_SPEED) */
    double hold_elapsed_s;  /* time spent in HOLD */
    bool throttle_cut;      /* latched when braking starts, released back in STANDBY */
    double absent_s;        /* BRAKING: how long no object has crossed the ego's path */
    int band;               /* BRAKING: speed band of the last tick (0 high, 1 middle, 2 low),
                             * -1 before the first: it only moves towards lower speeds */
} aeb_state_t;

typedef struct {
    bool brake_request_active;
    bool throttle_cut;
    bool warning_request;
    double decel_request_mps2; /* >= 0 */
    double brake_pedal_cmd;    /* 0..1 */
    uint8_t aeb_state;         /* AebState choice */
    uint8_t aeb_stage;         /* AebStage choice */
    uint8_t active_system;     /* ActiveSystem choice: Radar while it drives the request */
    uint8_t trigger;           /* AebTrigger choice */
    bool ttc_valid;
    double ttc_s;              /* valid only when ttc_valid */
    uint8_t fault_flags;
} aeb_outputs_t;

void aeb_logic_init(aeb_state_t *state);

/* One tick. dt_s = time since the previous tick. */
void aeb_logic_step(aeb_state_t *state, const aeb_inputs_t *inputs, double dt_s,
                    aeb_outputs_t *outputs);

/* Activation criteria for one target; vx/vy = target's ABSOLUTE velocity in the ego frame. */
bool aeb_activation_ok(double ego_speed_mps, double target_vx_mps, double target_vy_mps);

/* delta(v_ego) of eq. 5.11 (table of aeb_config.h, piecewise linear, clamped). */
double aeb_delta_s(double ego_speed_mps);

/* Crossing-point TTC of one radar object (eq. 5.7-5.11); false = no conflict. */
bool aeb_radar_ttc(const aeb_radar_object_t *object, double ego_speed_mps, double *ttc_s);

/* Some object still moves across the ego's path, towards it or on it (the release rule). */
bool aeb_threat_present(const aeb_radar_object_t *objects, size_t n, double ego_speed_mps);

/* Smallest TTC over the objects that meet the activation criteria; false = none. */
bool aeb_min_ttc(const aeb_radar_object_t *objects, size_t n, double ego_speed_mps,
                 double *ttc_s);

#endif /* AEB_LOGIC_H */
