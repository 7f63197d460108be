"""Every controller parameter, typed and bounded, so the loader, the live config path and the evaluator all
refuse the same bad values with a message naming the setting.

Conventions: REP-103 body frame (x forward, y left, z up, yaw positive counter-clockwise); SI units unless the
name says otherwise. Low-pass filters follow DroNet's `new = (1 − α)·old + α·target`, so α = 1 means no filtering
and a smaller α smooths more; α is defined per nominal period 1/rate_hz and rescaled to the actual time step.
"""

from __future__ import annotations

from typing import Annotated, Literal

import msgspec
from msgspec import Meta

from services.runtime.settings import NodeSettings

Gain = Annotated[float, Meta(ge=0.0, le=20.0)]
Alpha = Annotated[float, Meta(gt=0.0, le=1.0)]
Prob = Annotated[float, Meta(ge=0.0, le=1.0)]
Seconds = Annotated[float, Meta(ge=0.0, le=60.0)]
Deg = Annotated[float, Meta(ge=0.0, le=180.0)]
Speed = Annotated[float, Meta(ge=0.0, le=10.0)]
Rate = Annotated[float, Meta(ge=0.0, le=5.0)]
InputName = Literal["heading", "collision", "landing"]


class ControllerSettings(NodeSettings, kw_only=True, forbid_unknown_fields=True):
    # The airframe's response to yaw-rate commands (first-order time constant): the controller dead-reckons its
    # own yaw through it for the bearing-rate feed-forward; 0: the command is taken as done. The sim's UAV: 0.25 s.
    response_tau_s: Annotated[float, Meta(ge=0.0, le=5.0)] = 0.25
    # Loop and failsafe.
    rate_hz: Annotated[float, Meta(ge=1.0, le=200.0)] = 30.0  # command heartbeat, also the α reference period
    publish_on_input: bool = True  # also publish at once on each new heading (frame-to-command latency)
    stale_age_s: Annotated[float, Meta(ge=0.01, le=10.0)] = 0.3  # older (or invalid for longer) → hover
    require: list[InputName] = msgspec.field(default_factory=lambda: ["heading", "collision", "landing"])
    enabled: bool = True  # false: an operator hold, hover until set back
    duration_s: Annotated[float, Meta(gt=0.0, le=1e6)] | None = None  # run this long, then exit (tests, demo)
    # monotonic: the controller's own clock (flight). stamps: for a lockstep simulation whose time is not wall
    # time — the newest input stamp is `now`, a frame is handled once every required input of it (same frame_seq)
    # is in, one command per frame, no heartbeat; the failsafe runs on that time. frames: as stamps, but `now` is
    # frame_seq x `frame_period_s`, for the sim service in lockstep, whose world advances one frame period per
    # command while every service stamps its messages with the wall clock.
    clock: Literal["monotonic", "stamps", "frames"] = "monotonic"
    frame_period_s: Annotated[float, Meta(gt=0.0, le=10.0)] = 1.0 / 15.0  # clock=frames: the sim's 1 / fps

    # Output limits (applied to every command, whatever the state).
    max_vx_mps: Speed = 1.0
    # 0.7, not 0.5: a pad on a UGV driving sideways at 0.4 m/s, swinging under the UAV, saturated the centring at
    # 0.5 and the final descent began 0.23 m off (seed 400000 of world 400000 missed the pad; at 0.7 it lands).
    max_vy_mps: Speed = 0.7
    max_vz_mps: Speed = 0.5
    max_yaw_rate_radps: Rate = 1.0

    # Target choice among tracked UGVs: the nearest (largest box) or one track id.
    target: Literal["nearest", "track"] = "nearest"
    target_track_id: Annotated[int, Meta(ge=-1, le=2**31 - 1)] = -1
    switch_margin: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.25  # another UGV must look this much bigger
    # Tracks at least this confident (HeadingTarget.confidence) rank before the rest, whatever their size: a
    # near dark box the detector half-believed (~0.6) outgrew the UGV (~0.93) and held the UAV for 45 s (seed
    # 240051 of world 240000). 0 ranks by placement and size alone, the old rule.
    target_confidence: Prob = 0.8
    target_lost_s: Seconds = 1.0  # no target for this long → search
    # Target lost while approaching: keep flying forward at the approach speed (× (1 − p_coll)) this long before
    # searching. Near the end of an approach the UGV slips out of the bottom of C1 before C2 sees its pad; slowing
    # or turning there let a UGV driving away open the gap again (closed-loop timeouts with the detector in the loop).
    coast_s: Seconds = 2.0

    # Search: a slow yaw scan in place. After search_move_after_s without a target the UAV moves to look from
    # elsewhere: a straight leg of search_leg_s forward at search_vx_mps x (1 - p_coll) (none at the avoid level)
    # with the yaw held, then a full scan again, and so on. A UGV driving round a box 5 m off stayed behind it at
    # every pass of a scan in place (seed 310145 of world 310000, 45 s unseen). Forward is where C1 looks, so the
    # leg never goes where the camera has not. search_leg_s 0 with search_move_after_s 0: drift forward while
    # scanning from the start (a circle, radius vx / yaw rate).
    search_yaw_rate_radps: Annotated[float, Meta(ge=-5.0, le=5.0)] = 0.5  # a turn in 12.6 s
    search_vx_mps: Speed = 0.3
    search_move_after_s: Seconds = 12.6  # one full turn at the default rate
    search_leg_s: Seconds = 4.0

    # Align and approach: yaw-rate P control on the predicted heading.
    yaw_kp: Gain = 1.0  # rad/s per rad of heading error (higher oscillates with a 0.25 s yaw lag at 10 Hz)
    yaw_ki: Gain = 0.0  # rad/s per rad·s (off: the feed-forward removes the lag, an integral overshoots)
    yaw_ff: Annotated[float, Meta(ge=0.0, le=1.5)] = 1.0  # share of the target's estimated bearing rate fed forward
    bearing_rate_alpha: Alpha = 0.3  # low-pass on that estimate
    bearing_lead_s: Annotated[float, Meta(ge=0.0, le=2.0)] = 0.3  # extrapolate the rate this far ahead (its ramp)
    bearing_accel_alpha: Alpha = 0.3  # low-pass on the rate's ramp
    bearing_lead_max_gap_s: Annotated[float, Meta(ge=0.0, le=2.0)] = 0.15  # no lead when headings come further apart
    yaw_alpha: Alpha = 1.0
    # |error| within this → approach. 0.5, was 1.0: a 2-frame approach that began at 0.97° crossed the 1° criterion
    # as soon as the UAV moved (truth + 0.08° noise, 200 trials each, seeds 30000 / 40000: success 0.995 → 1.0).
    align_deg: Deg = 0.5
    realign_deg: Deg = 8.0  # |error| beyond this during approach → align
    approach_vx_mps: Speed = 0.8  # v_max of DroNet's (1 − p_coll)·v_max
    # While the target's box is smaller than far_target_area (normalised; 0.01 is about 7 m off in C1) the cap is
    # approach_far_vx_mps. A UGV 10-11 m off driving away at up to 0.4 m/s closed at ~0.45 m/s under the 0.8 cap
    # and the 45 s ran out 4 m short (seed 390004 of world 390000). DroNet's (1 − p_coll) applies as before.
    approach_far_vx_mps: Speed = 1.0
    far_target_area: Prob = 0.01
    approach_steer_mps: Speed = 1.0  # sideways speed while approaching: this × p_coll × DroNet's steering (0: off)
    # The strongest p_coll × steering of the approach is held until the UAV has flown drift_hold_m since (0: off;
    # 2.5 m is about the far end of DroNet's corridor, so an obstacle seen there has been passed), so the drift
    # away from an obstacle goes on after it leaves C1's view at the side. Seed 470099 of world 470000: a box 2 m
    # ahead-left read p 0.45, steering -0.44, then p 0.00 from 1.4 m on as it slid to the edge of the view; the
    # drift stopped, the UAV yawed left after its target and clipped the box.
    drift_hold_m: Annotated[float, Meta(ge=0.0, le=5.0)] = 2.5
    heading_slowdown_deg: Annotated[float, Meta(gt=0.0, le=180.0)] = 10.0  # speed × max(0, 1 − |err|/this)
    speed_alpha: Alpha = 0.3
    # Near the end of an approach the UGV fills the bottom of C1, and DroNet reads it (and, once an alarm is up,
    # the bare floor around it) as an obstacle: the UAV stopped 1.2 m short and sat in avoid until the UGV drove
    # off (seed 300083 of world 300000). DroNet was trained to flag a UGV in its corridor (0.7-2.6 m ahead) as
    # an obstacle, and fired on the target at 2.6-3 m (seed 310173 of world 310000: avoid <-> approach for 15 s).
    # Once the locked target's box has been this big (normalised area; 0.05 is about 3 m away in C1), the
    # approach does not enter avoid and keeps at least near_min_vx_mps: the UAV passes over
    # the UGV, which the sim keeps out of obstacles' way, and C2 takes over. 1.0 turns the rule off. The floor
    # must outrun a UGV driving away (the sim's are up to 0.4 m/s): at 0.3 the gap to 300083's grew 1.2 -> 1.9 m,
    # at 0.5 it landed at 38 s, but seed 360073 (a UGV leaving at ~0.34 m/s, p_coll 1.0 from 2.6 m on) closed at
    # 0.14 m/s and ran out the 45 s; 0.7 outruns the fastest UGV by 0.3 m/s.
    near_target_area: Prob = 0.05
    near_min_vx_mps: Speed = 0.7

    # Avoid: evasive side-step and yaw towards the free side (DroNet's steering) while p_coll is high.
    avoid_enter_prob: Prob = 0.7
    avoid_exit_prob: Prob = 0.4
    avoid_clear_s: Seconds = 0.5  # p_coll below the exit level this long → resume
    avoid_vy_mps: Speed = 0.3
    # The side-step's side is DroNet's steering sign when an avoid starts, then kept until the steering points the
    # other way by more than this (1.0: never, within one avoid). Following every sign (|steering| > 0.05) slid
    # the UAV back and forth in place between two boxes 2-3 m ahead until the avoid timeout (seed 370108 of world
    # 0; 340037 of world 340000); so did 0.3, as the steering swung +-0.3 with each slide. Kept, the side-step
    # passes the box in 10 s and 370108 lands at 28 s. Side-stepping never meets what DroNet sees ahead.
    avoid_flip_steer: Annotated[float, Meta(ge=0.0, le=1.0)] = 1.0
    # An avoid that starts within this long after the last one ended keeps that one's side (0: each chooses anew
    # from the steering). Seed 390173 of world 390000: a side-step along a box cleared it, the realign turned the
    # box back into view, and the next avoid, its steering +0.07, went back the other way for 6 s; timeout.
    avoid_side_keep_s: Seconds = 10.0
    # An alarm (p_coll >= avoid_enter_prob) is held until the UAV has flown alarm_hold_m (dead-reckoned from its
    # own commands) or turned alarm_hold_yaw_deg since the last one (0 m: off). Seed 400031 of world 400000:
    # aligning (no forward motion) 0.6 m in front of a box, DroNet read p 1.0, then 0.00 as the box came nearer
    # than its corridor, and the approach that followed flew into it.
    alarm_hold_m: Annotated[float, Meta(ge=0.0, le=5.0)] = 0.3
    alarm_hold_yaw_deg: Annotated[float, Meta(gt=0.0, le=180.0)] = 30.0
    # A target lost (align or approach) while the held alarm is up, before it has come near, is taken to be hidden
    # behind what DroNet sees: side-step (avoid) to look past it instead of scanning in place (false: search).
    # Seed 410025 of world 410000: the UGV 7.6 m off went behind a box 2 m ahead while the UAV aligned on it, and
    # a full 13 s scan on the spot found it again in the same place.
    avoid_when_lost: bool = True
    avoid_yaw_gain: Rate = 0.5  # rad/s per unit of steering
    # Still blocked after this → abort. 10 s aborted seed 130006 (every real model): the UGV drove past a pillar, the
    # UAV kept facing it so the pillar stayed ahead, and the alarm ended just after 10 s; with 20 s it landed.
    avoid_timeout_s: Seconds = 20.0

    # Land: C2 must see the pad on consecutive frames; centre on its offset, descend when centred.
    pad_confidence: Prob = 0.6
    pad_confirm_frames: Annotated[int, Meta(ge=1, le=100)] = 3
    pad_lost_s: Seconds = 1.0  # pad out of view this long while landing → abort
    # p_coll above this while landing (before the final descent) → abort. Off (1.0) by default: descending, the
    # UAV barely moves forward, and in closed-loop trials the rule aborted 12 of 200 landings for obstacles ahead.
    land_abort_prob: Prob = 1.0
    # p_coll above this while landing → climb clear (abort_climb_mps). Off (1.0) by default: with simulator truth it
    # removed collisions (seed 30000: 4 → 0), but with DroNet in the loop it cost landings (seeds 110044–110073:
    # success 0.60 with it, 0.73 without; aborts 4 against 1, collisions 2 against 1).
    land_climb_prob: Prob = 1.0
    centre_kp: Gain = 1.5  # m/s per unit of normalised offset
    centre_ki: Gain = 1.0  # integral term: follows a moving UGV without a steady lag
    # Anti-windup of that integral (see core): "clamp" caps it so it alone stays within the speed limit; "limit"
    # also stops it while the output is saturated; "none": the old rule, clamped at 2.
    centre_windup: Literal["clamp", "limit", "none"] = "clamp"
    centre_tolerance: Prob = 0.25  # |offset| within this → descend (in metres it shrinks as the UAV descends)
    # 0.5 (max_vz_mps), was 0.3: the less time spent low over a moving UGV, the less chance it carries the UAV
    # into an obstacle beside its path, which no camera here sees (truth inputs, 400 trials, seeds 30000 + 40000:
    # 8 such collisions at 0.3/0.4, 4 at 0.5/0.5; all real models, 60 trials, seed 160000: success 0.983 -> 1.0).
    descent_mps: Speed = 0.5
    touchdown_pad_size: Prob = 0.7  # pad this big in C2 (too close to see well): descend blind for touchdown_s
    touchdown_s: Seconds = 4.0  # then landed (no contact sensor: the timer stands for one)
    touchdown_hold: Literal["integral", "last"] = "integral"  # flown blind in the final descent (see core)
    touchdown_mps: Speed = 0.5  # descent speed of the final phase (faster: less drift while C2 sees too little)
    c2_up_is_forward: bool = True  # C2 image top points along body +x (else body −x)

    # Abort: climb for a while, then search again.
    abort_climb_mps: Speed = 0.3
    abort_climb_s: Seconds = 2.0

    def __post_init__(self) -> None:
        # Cross-field rules; msgspec reports a ValueError raised here as a validation error.
        if self.avoid_exit_prob >= self.avoid_enter_prob:
            raise ValueError("avoid_exit_prob must be below avoid_enter_prob")
        if self.realign_deg <= self.align_deg:
            raise ValueError("realign_deg must be above align_deg")
        if self.target == "track" and self.target_track_id < 0:
            raise ValueError("target 'track' needs target_track_id >= 0")
        if len(set(self.require)) != len(self.require):
            raise ValueError("require lists an input twice")
