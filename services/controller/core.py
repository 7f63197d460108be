"""The controller's state machine, free of transport: handed typed inputs and a clock, returns a command.

search → align → approach → (avoid ↔ approach) → land → landed, with abort and a failsafe hover.
Freshness is judged on the controller's own clock at receipt (`now` of the update that delivered a message), not
on publisher stamps, so clock skew between machines cannot make stale data look fresh. An invalid message never
replaces the last good one: it only lets that one age until the failsafe trips.
Each command carries the sequence of the frame whose input decided it — C1 (heading, collision) in flight,
C2 (landing) while landing — so latency can be traced end to end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from schemas.messages import CollisionRisk, HeadingEstimate, HeadingTarget, LandingStatus
from services.controller.settings import ControllerSettings

State = Literal["search", "align", "approach", "avoid", "land", "landed", "abort", "hover"]
InputName = Literal["heading", "collision", "landing"]
Message = HeadingEstimate | CollisionRisk | LandingStatus


@dataclass(frozen=True)
class Command:
    """The fields of a VelocityCommand, plus what the evaluator and status line want to see."""

    vx_mps: float
    vy_mps: float
    vz_mps: float
    yaw_rate_radps: float
    state: State
    reason: str
    frame_seq: int
    heading_error_deg: float | None = None
    target_id: int | None = None


@dataclass
class _Last:
    at_s: float
    msg: Message


def _clamp(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


def _sign(x: float) -> float:
    return 1.0 if x >= 0.0 else -1.0


class Controller:
    def __init__(self, settings: ControllerSettings, now_s: float = 0.0) -> None:
        self.s = settings
        self.state: State = "search"
        self._entered_s = now_s
        self._resume: State = "search"
        self._good: dict[InputName, _Last] = {}
        self._bad_since: dict[InputName, float] = {}
        self._last_now: float | None = None
        self._vx = 0.0
        self._yaw = 0.0
        self._target_id: int | None = None
        self._target_seen_s: float | None = None
        self._target_peak_area = 0.0  # the locked target's largest box so far (see _choose)
        self._clear_since: float | None = None
        self._pad_streak = 0
        self._pad_seen_s: float | None = None
        self._integral = (0.0, 0.0)
        self._yaw_i = 0.0
        self._avoid_side = 1.0
        self._avoid_side_chosen = False
        self._avoid_left_s: float | None = None  # when the last avoid ended (see avoid_side_keep_s)
        self._bearing_rate = 0.0
        self._bearing_accel = 0.0
        self._heading_gap = 0.0  # between the last two headings of the target
        self._prev_err: tuple[int, float, float, float] | None = None  # track id, error (rad), when, own yaw
        # Our own yaw, dead-reckoned from the yaw-rate commands through the airframe's first-order response (no
        # IMU here). A target's bearing in the lab frame is this plus its measured error.
        self._yaw_cmd_out = 0.0  # the yaw rate last commanded (after the limits)
        self._yaw_rate_est = 0.0
        self._yaw_angle = 0.0
        self._hold = (0.0, 0.0)
        self._touchdown_s: float | None = None
        # Dead-reckoned horizontal distance flown (from our own commands), and the last alarm: its probability and
        # where (distance flown, yaw) it was read. See alarm_hold_m.
        self._speed_out = 0.0
        self._flown_m = 0.0
        self._alarm: tuple[float, float, float] | None = None
        self._drift: tuple[float, float] | None = None  # the held p_coll × steering and where it was read (flown)

    def configure(self, settings: ControllerSettings) -> None:
        """Apply new settings live; the state and the filters carry on."""
        self.s = settings

    # --- inputs
    def _ingest(self, now: float, name: InputName, msg: Message | None) -> None:
        if msg is None:
            return
        if msg.header.valid:
            self._good[name] = _Last(now, msg)
            self._bad_since.pop(name, None)
            if isinstance(msg, LandingStatus):
                seen = msg.pad_visible and msg.confidence >= self.s.pad_confidence
                self._pad_streak = self._pad_streak + 1 if seen else 0
                if seen:
                    self._pad_seen_s = now
        else:
            self._bad_since.setdefault(name, now)

    def _stale_reason(self, now: float) -> str | None:
        for name in self.s.require:
            last = self._good.get(name)
            if last is None:
                bad = name in self._bad_since
                return f"{name} {'invalid' if bad else 'never received'}"
            age = now - last.at_s
            if age > self.s.stale_age_s:
                what = "invalid" if name in self._bad_since else "stale"
                return f"{name} {what}: last good {age:.2f} s ago > {self.s.stale_age_s:.2f} s"
        return None

    def _fresh(self, name: InputName, now: float) -> Message | None:
        last = self._good.get(name)
        if last is None or now - last.at_s > self.s.stale_age_s:
            return None
        return last.msg

    def _seq(self, name: InputName) -> int:
        last = self._good.get(name)
        return 0 if last is None else last.msg.frame_seq

    # --- target choice
    def _choose(self, est: HeadingEstimate | None) -> HeadingTarget | None:
        if est is None or not est.targets:
            return None
        if self.s.target == "track":
            return next((t for t in est.targets if t.track_id == self.s.target_track_id), None)
        # Confident tracks first (target_confidence), then boxes fully in view: one cut by the frame edge is either
        # a UGV partly out of view or not a UGV at all (a near obstacle taken for one flipped the choice back and
        # forth for a whole trial, seed 130039); then the biggest.
        sure = self.s.target_confidence

        def rank(t: HeadingTarget) -> tuple[bool, bool]:
            return t.confidence >= sure, not t.at_edge

        best = max(est.targets, key=lambda t: (*rank(t), t.area))
        locked = next((t for t in est.targets if self._target_id is not None and t.track_id == self._target_id), None)
        # Keep the current target (it may be slipping under C1) unless another, ranked no lower, looks
        # switch_margin bigger. A locked box cut by the frame edge understates its UGV, so it is measured by the
        # largest box it had while locked: near the end of an approach the UGV slips out of the bottom of C1 and
        # its box shrinks, and a second UGV further off overtook it and drew the UAV away 1.3 m short of the pad
        # (seed 240074 of world 240000, timeout).
        if locked is not None and locked.track_id >= 0:
            size = max(locked.area, self._target_peak_area) if locked.at_edge else locked.area
            if rank(best) < rank(locked) or best.area <= size * (1.0 + self.s.switch_margin):
                return locked
        return best

    def _near_target(self) -> bool:
        """The locked target has come close (near_target_area): from here on DroNet mostly sees that UGV."""
        return self._target_id is not None and self._target_peak_area >= self.s.near_target_area

    def _approach_vx(self, p: float, slow: float, area: float | None = None) -> float:
        # `area`: the target's box now (None when it is out of view). Far off (a small box), the cap is higher.
        far = area is not None and area < self.s.far_target_area and not self._near_target()
        vmax = self.s.approach_far_vx_mps if far else self.s.approach_vx_mps
        vx = (1.0 - p) * vmax * slow
        return max(vx, self.s.near_min_vx_mps * slow) if self._near_target() else vx

    def _held_alarm(self, p: float) -> float:
        """p_coll, held at the last alarm's level (>= avoid_enter_prob) until the UAV has flown alarm_hold_m or
        turned alarm_hold_yaw_deg since: DroNet cannot see an obstacle nearer than its corridor (~0.7 m), so an
        alarm that ends while the UAV stands still (aligning) means the obstacle is closer, not gone."""
        if p >= self.s.avoid_enter_prob:
            self._alarm = (p, self._flown_m, self._yaw_angle)
            return p
        if self._alarm is None or self.s.alarm_hold_m <= 0.0:
            return p
        level, flown, yaw = self._alarm
        turned = abs(math.degrees(self._yaw_angle - yaw))
        if self._flown_m - flown >= self.s.alarm_hold_m or turned >= self.s.alarm_hold_yaw_deg:
            self._alarm = None
            return p
        return max(p, level)

    def _held_drift(self, drift: float) -> float:
        """p_coll × steering, or the strongest one read within the last drift_hold_m flown: DroNet stops seeing an
        obstacle as it slides out of C1's view at the side, well before the UAV has passed it."""
        hold = self.s.drift_hold_m
        if hold <= 0.0:
            return drift
        small = abs(drift) < 0.02  # DroNet's noise floor: nothing to steer by, nor to remember
        if self._drift is not None and self._flown_m - self._drift[1] < hold:
            held = self._drift[0]
            if small or (abs(held) > abs(drift) and _sign(held) == _sign(drift)):
                return held
        self._drift = None if small else (drift, self._flown_m)
        return drift

    def _slipped_away(self, est: Message | None, now: float) -> bool:
        """The locked target is missing from the estimate, last seen within coast_s."""
        ids = {t.track_id for t in est.targets} if isinstance(est, HeadingEstimate) else set()
        seen = self._target_seen_s
        return self._target_id not in ids and seen is not None and now - seen <= self.s.coast_s

    # --- the loop
    def update(
        self,
        now: float,
        heading: HeadingEstimate | None = None,
        collision: CollisionRisk | None = None,
        landing: LandingStatus | None = None,
    ) -> Command:
        """Advance to `now` (seconds, monotonic) with whatever messages arrived since the last call."""
        dt = 0.0 if self._last_now is None else max(0.0, now - self._last_now)
        self._last_now = now
        self._advance_response(dt)
        self._flown_m += self._speed_out * dt
        self._ingest(now, "heading", heading)
        self._ingest(now, "collision", collision)
        self._ingest(now, "landing", landing)
        if self.state == "landed":
            return self._out(0, 0, 0, 0, "touched down", self._seq("landing"))
        if not self.s.enabled:
            return self._hover(now, "disabled by config")
        stale = self._stale_reason(now)
        if stale is not None:
            return self._hover(now, stale)
        if self.state == "hover":
            self._enter(now, "align" if self._resume in ("approach", "avoid") else self._resume)
        return self._step(now, dt)

    def _step(self, now: float, dt: float) -> Command:
        est = self._fresh("heading", now)
        coll = self._fresh("collision", now)
        pad = self._fresh("landing", now)
        target = self._choose(est if isinstance(est, HeadingEstimate) else None)
        switched = target is not None and self._target_id is not None and target.track_id != self._target_id
        if switched and self.state == "approach" and self._slipped_away(est, now):
            # The target being approached left C1 (it slips under the UAV near the end): coast on towards its pad
            # rather than turn to another UGV in view (seed 140028: three UGVs, the near one dropped 1 m short).
            target, switched = None, False
        if target is not None:
            if target.track_id != self._target_id:
                self._target_peak_area = 0.0
            self._target_id = target.track_id
            self._target_seen_s = now
            self._target_peak_area = max(self._target_peak_area, target.area)
        p = coll.probability if isinstance(coll, CollisionRisk) else 0.0
        # What going forward is judged on: the held alarm, except near the target, where DroNet sees the UGV.
        held = self._held_alarm(p)
        near = self._near_target()
        p_go = p if near else held
        steer = coll.steering if isinstance(coll, CollisionRisk) else 0.0
        pad_ok = self._pad_streak >= self.s.pad_confirm_frames and isinstance(pad, LandingStatus)
        patience = self.s.coast_s if self.state == "approach" else self.s.target_lost_s
        lost = self._target_seen_s is None or now - self._target_seen_s > patience
        in_state = now - self._entered_s

        if self.state in ("search", "align", "approach") and pad_ok:
            self._enter(now, "land")
        elif self.state == "search" and target is not None:
            self._enter(now, "align")
        elif self.state in ("align", "approach") and target is None and lost:
            hidden = self.s.avoid_when_lost and p_go >= self.s.avoid_enter_prob and not near
            self._enter(now, "avoid" if hidden else "search")
        elif self.state == "align" and target is not None and abs(target.heading_deg) <= self.s.align_deg:
            self._enter(now, "approach")
        elif self.state == "approach" and p_go >= self.s.avoid_enter_prob and not near:
            self._enter(now, "avoid")
        elif (
            self.state == "approach"
            and target is not None
            and (switched or abs(target.heading_deg) > self.s.realign_deg)
        ):
            self._enter(now, "align")  # a new target is approached only once aligned on it
        elif self.state == "avoid":
            self._clear_since = (self._clear_since or now) if p_go < self.s.avoid_exit_prob else None
            if self._clear_since is not None and now - self._clear_since >= self.s.avoid_clear_s:
                self._enter(now, "align")
            elif in_state > self.s.avoid_timeout_s:
                self._enter(now, "abort")
        elif (
            self.state == "land"
            and self._touchdown_s is None
            and (self._pad_seen_s is None or now - self._pad_seen_s > self.s.pad_lost_s or p > self.s.land_abort_prob)
        ):
            self._enter(now, "abort")  # pad lost, or something in the way while there is still height to climb
        elif self.state == "abort" and in_state >= self.s.abort_climb_s:
            self._enter(now, "search")

        c1 = max(self._seq("heading"), self._seq("collision"))
        if self.state == "search":
            return self._search(dt, now - self._entered_s, p, c1)
        if self.state in ("align", "approach"):
            return self._track(dt, target, p_go, steer, c1)
        if self.state == "avoid":
            return self._avoid(dt, target, p, steer)
        if self.state == "land":
            return self._land(now, dt, pad if isinstance(pad, LandingStatus) else None, p, steer)
        return self._fly(dt, 0.0, 0.0, self.s.abort_climb_mps, 0.0, "climbing clear", c1)  # abort

    def _search(self, dt: float, in_state: float, p: float, seq: int) -> Command:
        """Scan in place; after search_move_after_s, straight legs forward between full scans (see settings)."""
        s = self.s
        yaw, vx, why = s.search_yaw_rate_radps, 0.0, "no target"
        if in_state >= s.search_move_after_s:
            turn = 2.0 * math.pi / abs(s.search_yaw_rate_radps) if s.search_yaw_rate_radps else 0.0
            cycle = s.search_leg_s + turn
            on_leg = s.search_leg_s > 0.0 and (in_state - s.search_move_after_s) % cycle < s.search_leg_s
            if on_leg or s.search_leg_s == 0.0:
                vx = (1.0 - p) * s.search_vx_mps if p < s.avoid_enter_prob else 0.0
                why = "no target, moving to look elsewhere"
            if on_leg:
                yaw = 0.0
        return self._fly(dt, vx, 0.0, 0.0, yaw, why, seq)

    def _avoid(self, dt: float, target: HeadingTarget | None, p: float, steer: float) -> Command:
        """Side-step towards the free side with no forward speed; keep facing the target when it is in view (so
        the approach resumes straight away), else yaw with the steering."""
        # The side is chosen once, when the avoid starts, and changed only when the steering clearly says the other
        # side is freer (avoid_flip_steer): a clearing corridor, or one between two obstacles, reads steering ≈ 0.
        flip = _sign(steer) != self._avoid_side and abs(steer) > self.s.avoid_flip_steer
        if abs(steer) > 0.05 and (not self._avoid_side_chosen or flip):
            self._avoid_side = _sign(steer)
            self._avoid_side_chosen = True
        vy = self._avoid_side * self.s.avoid_vy_mps
        why = f"p_coll {p:.2f}, steering {steer:+.2f}"
        yaw = self._yaw_towards(dt, target) if target is not None else self.s.avoid_yaw_gain * steer
        return self._fly(dt, 0.0, vy, 0.0, yaw, why, self._seq("collision"))

    def _advance_response(self, dt: float) -> None:
        """Run the last yaw-rate command through a first-order lag of `response_tau_s` over `dt` (exactly): the
        new rate, and the yaw it integrates to."""
        if dt <= 0.0:
            return
        u, w0, tau = self._yaw_cmd_out, self._yaw_rate_est, self.s.response_tau_s
        decay = math.exp(-dt / tau) if tau > 0.0 else 0.0
        self._yaw_angle += u * dt + (w0 - u) * tau * (1.0 - decay)
        self._yaw_rate_est = u + (w0 - u) * decay

    def _yaw_towards(self, dt: float, target: HeadingTarget) -> float:
        err = math.radians(target.heading_deg)
        # PI on the heading; the integral is clamped so it alone never asks for more than the yaw-rate limit.
        cap = self.s.max_yaw_rate_radps / self.s.yaw_ki if self.s.yaw_ki > 0 else 0.0
        self._yaw_i = _clamp(self._yaw_i + err * dt, cap)
        # The target's bearing rate in the lab frame: the error's rate plus our own yaw rate. Fed forward, it turns
        # the UAV with a crossing target instead of waiting for the error to build up. Our yaw rate is the modelled
        # response, not the command: while a turn spins up, the command runs ahead of the airframe, and taking it
        # for our rate read as target motion and overshot the alignment.
        # Measured between heading messages (their receipt times), not between updates: an update that reuses
        # the last heading adds no rate information, whatever else arrived.
        last = self._good.get("heading")
        now = last.at_s if last is not None else (self._last_now or 0.0)
        prev = self._prev_err
        gap = now - prev[2] if prev is not None else 0.0
        if prev is not None and prev[0] == target.track_id and 0.0 < gap <= 0.5:
            meas = (err - prev[1] + self._yaw_angle - prev[3]) / gap
            b = self._alpha(self.s.bearing_rate_alpha, gap)
            rate = (1.0 - b) * self._bearing_rate + b * meas
            c = self._alpha(self.s.bearing_accel_alpha, gap)
            self._bearing_accel = (1.0 - c) * self._bearing_accel + c * (rate - self._bearing_rate) / gap
            self._bearing_rate = rate
        elif prev is None or gap > 0.0:
            self._bearing_rate = 0.0
            self._bearing_accel = 0.0
        if prev is None or gap > 0.0:  # a second update at the same instant adds no rate information
            self._prev_err = (target.track_id, err, now, self._yaw_angle)
        # A crossing UGV's bearing rate ramps up as the UAV closes in; the lead term extrapolates the rate over the
        # loop's lag (airframe response + filter + a frame) so the turn keeps up with the ramp.
        # Only on a fast heading stream: from headings 0.25 s apart (the real-time demo at ~4 fps, frames ~0.1 s old)
        # the slope of a rate is mostly latency and noise, and the lead set the yaw loop swinging ±10°.
        if gap > 0.0:
            self._heading_gap = gap
        lead = self.s.bearing_lead_s if 0.0 < self._heading_gap <= self.s.bearing_lead_max_gap_s else 0.0
        ff = self._bearing_rate + lead * self._bearing_accel
        return self.s.yaw_kp * err + self.s.yaw_ki * self._yaw_i + self.s.yaw_ff * ff

    def _track(self, dt: float, target: HeadingTarget | None, p: float, steer: float, seq: int) -> Command:
        # Approaching, drift sideways by DroNet's steering weighted by its probability: a pillar at 0.3-0.4 held
        # p below the avoid level with steering +0.45 for 2 s, and the UAV, flying straight at the UGV, clipped
        # it with its side (seed 270184 of world 270000). The yaw still faces the target.
        vy = self.s.approach_steer_mps * self._held_drift(p * steer) if self.state == "approach" else 0.0
        if target is None:  # lost (e.g. the UGV slips under C1 at the end of the approach): coast straight on
            vx = self._approach_vx(p, 1.0) if self.state == "approach" else 0.0
            return self._fly(dt, vx, vy, 0.0, 0.0, "target lost", seq)
        err_deg = target.heading_deg
        yaw = self._yaw_towards(dt, target)
        vx = 0.0
        if self.state == "approach":
            slow = max(0.0, 1.0 - abs(err_deg) / self.s.heading_slowdown_deg)
            vx = self._approach_vx(p, slow, target.area)
        why = f"target {target.track_id} at {err_deg:+.2f} deg, p_coll {p:.2f}"
        cmd = self._fly(dt, vx, vy, 0.0, yaw, why, seq)
        return Command(
            cmd.vx_mps, cmd.vy_mps, cmd.vz_mps, cmd.yaw_rate_radps, cmd.state, cmd.reason, seq, err_deg, target.track_id
        )

    def _land(self, now: float, dt: float, pad: LandingStatus | None, p: float, steer: float) -> Command:
        seq = self._seq("landing")
        seen = pad is not None and pad.pad_visible
        final = self._touchdown_s is not None
        if final and now - self._touchdown_s >= self.s.touchdown_s:  # type: ignore[operator]
            self._enter(now, "landed")
            return self._out(0, 0, 0, 0, "touched down", seq)
        if p > self.s.land_climb_prob:
            # Something in the way: the UGV carries its pad past an obstacle the UAV, wider and higher, would clip
            # (every collision in 200 truth-input trials, seed 30000). Climb, nothing forward, sideways only towards
            # the free side (DroNet's steering) as in avoid; the descent starts afresh once clear.
            self._touchdown_s = None
            vx, vy = self._centre(dt, pad) if seen and pad is not None else self._hold
            if abs(steer) > 0.05:
                self._avoid_side = _sign(steer)
            vy = self._avoid_side * max(abs(vy), self.s.avoid_vy_mps)
            why = f"climbing clear: p_coll {p:.2f}, steering {steer:+.2f}"
            return self._out(min(vx, 0.0), vy, self.s.abort_climb_mps, 0.0, why, seq)
        if not seen or pad is None:
            # Pad briefly out of view (or, in the final descent, too close to see): keep the last velocity, which
            # follows the UGV; never descend blind except in the final descent.
            vx, vy = self._final_hold() if final else self._hold
            vz = -self.s.touchdown_mps if final else 0.0
            return self._out(vx, vy, vz, 0.0, "final descent" if final else "pad out of view", seq)
        vx, vy = self._centre(dt, pad)
        centred = max(abs(pad.offset_x), abs(pad.offset_y)) <= self.s.centre_tolerance
        if centred and pad.size >= self.s.touchdown_pad_size and not final:
            self._touchdown_s = now
            final = True
        vz = -(self.s.touchdown_mps if final else self.s.descent_mps) if centred or final else 0.0
        why = f"pad at ({pad.offset_x:+.2f}, {pad.offset_y:+.2f}) size {pad.size:.2f}"
        return self._out(vx, vy, vz, 0.0, ("final descent: " if final else "") + why, seq)

    def _final_hold(self) -> tuple[float, float]:
        """The velocity flown blind in the final descent. `integral`: the PI's integral term alone, its estimate of
        the UGV's velocity; the proportional part answers offsets measured while the pad overflows C2, which jump
        between frames (seed 170000: −0.20/+0.24 to +0.03/−0.02), and held for the whole blind phase it carried
        the UAV off the pad. `last`: the last command, P term included."""
        if self.s.touchdown_hold == "last":
            return self._hold
        ix, iy = self._integral
        return self.s.centre_ki * ix, self.s.centre_ki * iy

    def _centre(self, dt: float, pad: LandingStatus) -> tuple[float, float]:
        """PI on the pad's offset in C2. Image +y is down; with the image top along body +x, a pad below centre
        lies behind. Image +x is right, which is body −y."""
        fwd = -pad.offset_y if self.s.c2_up_is_forward else pad.offset_y
        left = -pad.offset_x if self.s.c2_up_is_forward else pad.offset_x
        ix, iy = self._integral
        # Anti-windup. While a pad far off-centre saturates the speed limit, the old integral (clamped only at 2,
        # four times the sideways limit) built up meanwhile, and once the pad was centred it carried the UAV on
        # past it: the pad slid out of C2 during the descent and the landing aborted (seeds 230174, 230188).
        # "clamp" (default): the integral alone never asks for more than the speed limit, which is still above any
        # UGV's speed, so it goes on learning the UGV's velocity while the UAV chases. "limit" also stops
        # integrating while the output is saturated; it learned the velocity too slowly for the blind final
        # descent (PadNet in the loop, 100 trials: one touchdown 0.27 m off centre, none with "clamp").
        ix = self._integrate(ix, fwd, dt, self.s.max_vx_mps)
        iy = self._integrate(iy, left, dt, self.s.max_vy_mps)
        self._integral = (ix, iy)
        vx = self.s.centre_kp * fwd + self.s.centre_ki * ix
        vy = self.s.centre_kp * left + self.s.centre_ki * iy
        self._vx = vx
        self._hold = (vx, vy)
        return vx, vy

    def _integrate(self, i: float, err: float, dt: float, limit: float) -> float:
        """One axis of the centring integral, under `centre_windup`; `limit` is that axis's speed limit."""
        ki, mode = self.s.centre_ki, self.s.centre_windup
        if mode == "none" or (mode == "clamp" and ki <= 0.0):
            return _clamp(i + err * dt, 2.0)
        if ki <= 0.0:  # "limit" with no integral gain: nothing to integrate
            return i
        if mode == "limit":
            out = self.s.centre_kp * err + ki * i
            if abs(out) >= limit and out * err > 0.0:
                return i
        return _clamp(i + err * dt, limit / ki)

    # --- outputs
    def _alpha(self, alpha: float, dt: float) -> float:
        # α is per nominal period; rescale so the filter's time constant does not depend on the update rate.
        return 1.0 - (1.0 - alpha) ** (dt * self.s.rate_hz) if alpha < 1.0 else 1.0

    def _fly(self, dt: float, vx: float, vy: float, vz: float, yaw: float, why: str, seq: int) -> Command:
        a = self._alpha(self.s.speed_alpha, dt)
        self._vx = (1.0 - a) * self._vx + a * vx
        b = self._alpha(self.s.yaw_alpha, dt)
        self._yaw = (1.0 - b) * self._yaw + b * yaw
        return self._out(self._vx, vy, vz, self._yaw, why, seq)

    def _out(self, vx: float, vy: float, vz: float, yaw: float, why: str, seq: int) -> Command:
        s = self.s
        self._yaw_cmd_out = _clamp(yaw, s.max_yaw_rate_radps)
        vx, vy = _clamp(vx, s.max_vx_mps), _clamp(vy, s.max_vy_mps)
        self._speed_out = math.hypot(vx, vy)
        return Command(
            vx,
            vy,
            _clamp(vz, s.max_vz_mps),
            self._yaw_cmd_out,
            self.state,
            why[:512],
            seq,
        )

    def _hover(self, now: float, why: str) -> Command:
        if self.state != "hover":
            self._resume = self.state
            self._enter(now, "hover")
        seq = max(self._seq("heading"), self._seq("collision"))
        self._yaw_cmd_out = 0.0
        self._speed_out = 0.0
        return Command(0.0, 0.0, 0.0, 0.0, "hover", why[:512], seq)

    def _enter(self, now: float, state: State) -> None:
        if state == self.state:
            return
        if self.state == "avoid":
            self._avoid_left_s = now
        self.state = state
        self._entered_s = now
        self._clear_since = None
        self._drift = None  # a held drift is the approach's own: an avoid or a realign reads the scene anew
        # An avoid soon after the last one keeps its side (avoid_side_keep_s); any other starts afresh.
        left = self._avoid_left_s
        self._avoid_side_chosen = state == "avoid" and left is not None and now - left <= self.s.avoid_side_keep_s
        if state in ("hover", "search", "land", "abort"):
            self._vx = 0.0
            self._yaw = 0.0
            self._yaw_i = 0.0
            self._prev_err = None
        if state == "land":
            self._integral = (0.0, 0.0)
            self._pad_seen_s = now
            self._touchdown_s = None
