/*
 * aeb_config.h - calibration of the example AEB firmware (the one header to edit).
 *
 * Every value is a compile-time constant, edited here. The activation thresholds are also
 * #ifndef-guarded so that a calibration run can override them from the make command line, e.g.
 *   make -C examples/firmware_c EXTRA_CPPFLAGS='-DAEB_VY_MIN_MPS=0.556'
 * Sources are given per value. "paper" = /work/shared/reference/intersection-aeb-paper.tex,
 * section "Description of the Setup" (commercial system) and eq. 5.7-5.11; "emulator" = the
 * Python ECU emulator (aeb_hil/ecu_emulator/logic), whose documented choices this firmware mirrors.
 *
 * Wire-level facts (CAN IDs, periods, scalings, VAL_ tables, E2E protection, signal ranges)
 * do NOT live here: they come from aeb_hil/dbc/vehicle.dbc through the generated headers.
 */
#ifndef AEB_CONFIG_H
#define AEB_CONFIG_H

#define AEB_KMH_TO_MPS (1.0 / 3.6)

/* --- activation criteria (paper, "Current System Architecture") -------------------------- */
/* Target path orthogonal: 45 deg < |atan2(vy, vx)| < 135 deg on the target's ABSOLUTE
 * velocity in the ego frame (relative velocity + ego speed). Strict at both bounds. */
#ifndef AEB_PATH_ANGLE_MIN_DEG
#define AEB_PATH_ANGLE_MIN_DEG 45.0
#endif
#ifndef AEB_PATH_ANGLE_MAX_DEG
#define AEB_PATH_ANGLE_MAX_DEG 135.0
#endif
/* |vy| > threshold, strict. Calibrated (tools/calibrate.py, docs/calibration.md): the paper's
 * "|vy| > 2" read as 2 km/h = 0.5556 m/s, so that the paper's 5 km/h targets activate (with
 * 2 m/s they never do, yet both result maps show them avoided). Same as the emulator's
 * ActivationParams.target_vy_min_mps; the literal 2 m/s reading is -DAEB_VY_MIN_MPS=2.0. */
#ifndef AEB_VY_MIN_MPS
#define AEB_VY_MIN_MPS 0.5555555555555556 /* 2 km/h */
#endif
/* 5 km/h <= v_ego <= 60 km/h, inclusive (paper). */
#ifndef AEB_EGO_SPEED_MIN_MPS
#define AEB_EGO_SPEED_MIN_MPS (5.0 * AEB_KMH_TO_MPS)
#endif
#ifndef AEB_EGO_SPEED_MAX_MPS
#define AEB_EGO_SPEED_MAX_MPS (60.0 * AEB_KMH_TO_MPS)
#endif

/* --- crossing-point TTC (paper eq. 5.7-5.11) --------------------------------------------- */
/* delta(v_ego) of eq. 5.11: piecewise-linear over ego speed, clamped at the table ends.
 * Calibrated (tools/calibrate.py, docs/calibration.md): 1.8 s at every speed, as the emulator's
 * TtcParams (the maps only bound delta from below: 1.57 s for a 5 km/h target). */
#define AEB_DELTA_TABLE_LEN 4
#define AEB_DELTA_SPEED_POINTS_MPS                                                      \
    {0.0, 20.0 * AEB_KMH_TO_MPS, 40.0 * AEB_KMH_TO_MPS, 60.0 * AEB_KMH_TO_MPS}
#define AEB_DELTA_VALUES_S {0.3, 0.3, 0.3, 0.3}
/* ... plus extent / speed terms: half a vehicle length over the target speed, half a vehicle
 * width over the ego speed (TtcParams.delta_target_extent_m, delta_ego_extent_m) */
#define AEB_DELTA_TARGET_EXTENT_M 2.2
#define AEB_DELTA_EGO_EXTENT_M 0.9
/* A vehicle slower than this never reaches the crossing point (emulator TtcParams). */
#define AEB_TTC_MIN_SPEED_MPS 0.1
/* |sin| of the angle between the paths below which they count as parallel (emulator). */
#define AEB_PARALLEL_SIN_TOL 1e-6

/* --- triggers ----------------------------------------------------------------------------- */
#define AEB_TTC_BRAKE_S 1.5   /* paper: deceleration request once TTC < 1.5 s */
#define AEB_TTC_WARNING_S 2.5 /* assumption (emulator): warning ahead of braking */

/* --- velocity-staged braking (paper, figure "Scheme of Commercial AEB Logic") ------------ */
/* v_b, v_a read from the scheme's proportions; levels calibrated against the paper's result
 * maps (tools/calibrate.py, docs/calibration.md), the same as the emulator's RadarAebParams. */
#define AEB_SPEED_B_MPS (20.0 * AEB_KMH_TO_MPS) /* v <= v_b: Level C */
#define AEB_SPEED_A_MPS (40.0 * AEB_KMH_TO_MPS) /* v_b < v <= v_a: Level A 300 ms, then B */
#define AEB_LEVEL_A_MPS2 3.5
#define AEB_LEVEL_B_MPS2 8.0
#define AEB_LEVEL_C_MPS2 10.0
/* Stage selection: the calibrated emulator re-evaluates the stage from the CURRENT speed every
 * tick (RadarAebParams.stage_from_start_speed = False: the request steps A -> B -> C as the
 * ego slows; the 300 ms Level A of the middle band is counted from the start of braking, as in
 * the emulator). 1 = stage chosen once, from the speed at brake start (the old behaviour). */
#ifndef AEB_STAGE_FROM_START_SPEED
#define AEB_STAGE_FROM_START_SPEED 0
#endif
#define AEB_STAGE_A_TIME_S 0.3        /* paper: Level A for 300 ms in stage B */
#define AEB_STANDSTILL_SPEED_MPS 0.2  /* assumption (emulator): "complete stop" */
#define AEB_HOLD_TIME_S 2.0           /* assumption (emulator): standstill hold duration */
#define AEB_HOLD_PEDAL_CMD 0.3        /* assumption (emulator): pedal held at standstill */
#define AEB_TIME_EPS_S 1e-9           /* float tolerance on accumulated tick times */
/* Release (emulator RadarAebParams.release_after_s, EcuParams.path_half_width_m): braking ends
 * when no object has moved across the ego's path, towards it or on it (|dy| <= the half
 * width), for this long: a ghost or forged object stops costing speed once its frames end. */
#define AEB_RELEASE_AFTER_S 0.05
#define AEB_PATH_HALF_WIDTH_M 2.5

/* --- brake pedal command (feed-forward only) ---------------------------------------------- */
/* pedal = decel / AEB_DECEL_PER_UNIT_PEDAL_MPS2, clipped to [0, 1] (lead's brief). No
 * feedback on the measured deceleration: the example has no PI controller (the emulator runs
 * eq. 5.30 with feed-forward at 12 m/s^2 per unit pedal). */
#define AEB_DECEL_PER_UNIT_PEDAL_MPS2 10.0

/* --- bus shell ----------------------------------------------------------------------------- */
#define AEB_TIMEOUT_CYCLES 3          /* an input is stale after 3 of its DBC periods */
#define AEB_MAX_COUNTER_DELTA 3       /* aeb_hil/dbc/codec.py: delta 2..3 = OK_SOME_LOST, more = bad */
#define AEB_E2E_FAULT_HOLD_S 0.5      /* FaultFlags.E2E stays set this long (emulator node) */
/* A radar object reaches the logic only while its slot was updated this recently (emulator
 * TrackerParams.use_within_s: one 50 ms radar cycle plus jitter); the slot stays "alive" for
 * the sensor's fault flag for the usual AEB_TIMEOUT_CYCLES. */
#define AEB_OBJECT_USE_WITHIN_US 70000
/* Start-up (emulator EcuNodeParams.startup_s): until the first input frame is stored, for at
 * most this long after the first tick, missing inputs are no fault: the missing-input bits are
 * masked and FAULT shows as STANDBY. */
#define AEB_STARTUP_US 300000

/* FaultFlags bits: DBC comment of AEB_Status.FaultFlags ("Bit 0 speed, 1 IMU, 2 radar,
 * 3 GNSS, 4 V2X, 5 tyre, 6 E2E"); a comment, not a VAL_ table, hence spelled out here. */
#define AEB_FAULT_SPEED 0x01u
#define AEB_FAULT_IMU 0x02u
#define AEB_FAULT_RADAR 0x04u
#define AEB_FAULT_E2E 0x40u
#define AEB_FAULT_MISSING_INPUT (AEB_FAULT_SPEED | AEB_FAULT_IMU | AEB_FAULT_RADAR)

#endif /* AEB_CONFIG_H */
