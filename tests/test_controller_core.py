"""Contract tests of the controller's state machine: every transition, the failsafe, the limits, target choice."""

from __future__ import annotations

import math

import msgspec
import pytest

from schemas.messages import CollisionRisk, Header, HeadingEstimate, HeadingTarget, LandingStatus
from services.controller.core import Command, Controller
from services.controller.settings import ControllerSettings

DT = 1.0 / 30.0


def hdr(seq: int, valid: bool = True) -> Header:
    return Header(stamp_ns=0, seq=seq, source="test", valid=valid)


Target = tuple[int, float, float] | tuple[int, float, float, bool] | tuple[int, float, float, bool, float]


def heading(seq: int, *targets: Target, valid: bool = True) -> HeadingEstimate:
    """targets: (track_id, heading_deg, area[, at_edge[, confidence]])."""
    tg = [
        HeadingTarget(
            track_id=t[0],
            heading_deg=t[1],
            area=t[2],
            at_edge=bool(t[3]) if len(t) > 3 else False,
            confidence=float(t[4]) if len(t) > 4 else 1.0,
        )
        for t in targets
    ]
    return HeadingEstimate(header=hdr(seq, valid), frame_seq=seq, targets=tg)


def coll(seq: int, p: float = 0.0, steer: float = 0.0, valid: bool = True) -> CollisionRisk:
    return CollisionRisk(header=hdr(seq, valid), frame_seq=seq, probability=p, steering=steer)


def pad(seq: int, visible: bool = False, ox: float = 0.0, oy: float = 0.0, size: float = 0.2) -> LandingStatus:
    return LandingStatus(
        header=hdr(seq),
        frame_seq=seq,
        pad_visible=visible,
        confidence=0.9 if visible else 0.0,
        offset_x=ox,
        offset_y=oy,
        size=size,
    )


class Sim:
    """Drives a controller at 30 Hz with every input fresh unless told otherwise."""

    def __init__(self, **overrides: object) -> None:
        self.s = msgspec.convert(overrides, ControllerSettings)
        self.ctl = Controller(self.s)
        self.t = 0.0
        self.seq = 0

    def step(
        self,
        targets: tuple[Target, ...] = (),
        p: float = 0.0,
        steer: float = 0.0,
        landing: LandingStatus | None = None,
        send: tuple[str, ...] = ("heading", "collision", "landing"),
    ) -> Command:
        self.t += DT
        self.seq += 1
        h = heading(self.seq, *targets) if "heading" in send else None
        c = coll(self.seq, p, steer) if "collision" in send else None
        ld = (landing or pad(self.seq)) if "landing" in send else None
        return self.ctl.update(self.t, h, c, ld)

    def run(self, n: int, **kw: object) -> Command:
        cmd = self.step(**kw)  # type: ignore[arg-type]
        for _ in range(n - 1):
            cmd = self.step(**kw)  # type: ignore[arg-type]
        return cmd


def test_search_scans_without_a_target() -> None:
    sim = Sim(search_yaw_rate_radps=0.3)
    cmd = sim.run(5)
    assert cmd.state == "search"
    assert cmd.yaw_rate_radps == pytest.approx(0.3)
    assert cmd.vx_mps == 0.0 and cmd.vz_mps == 0.0


def test_search_moves_to_look_elsewhere_after_a_turn_unless_blocked() -> None:
    # After search_move_after_s: a straight leg (yaw held, forward at search_vx_mps x (1 - p_coll), none at the
    # avoid level) of search_leg_s, then a full scan, then another leg.
    sim = Sim(search_yaw_rate_radps=1.0, search_move_after_s=1.0, search_leg_s=1.0, search_vx_mps=0.3, speed_alpha=1.0)
    assert sim.run(int(0.9 / DT)).vx_mps == 0.0
    cmd = sim.run(int(0.2 / DT), p=0.5)
    assert cmd.state == "search" and cmd.vx_mps == pytest.approx(0.15) and cmd.yaw_rate_radps == 0.0
    assert sim.step(p=0.8).vx_mps == 0.0  # blocked: no forward speed
    cmd = sim.run(int(1.0 / DT))  # the leg is over: scanning again, in place
    assert cmd.vx_mps == 0.0 and cmd.yaw_rate_radps == pytest.approx(1.0)
    cmd = sim.run(int(2 * math.pi / DT))  # one turn later, the next leg
    assert cmd.vx_mps == pytest.approx(0.3) and cmd.yaw_rate_radps == 0.0
    sim = Sim(search_move_after_s=0.0, search_leg_s=0.0, search_vx_mps=0.3, speed_alpha=1.0)
    cmd = sim.step()  # a drift while scanning from the start
    assert cmd.vx_mps == pytest.approx(0.3) and cmd.yaw_rate_radps == pytest.approx(0.5)


def test_search_to_align_turns_towards_the_target() -> None:
    sim = Sim(yaw_kp=2.0, yaw_ki=0.0, yaw_ff=0.0)
    sim.run(3)
    cmd = sim.step(targets=((1, 20.0, 0.01),))
    assert cmd.state == "align"
    assert cmd.yaw_rate_radps == pytest.approx(2.0 * math.radians(20.0))  # REP-103: UGV left → turn left
    cmd = sim.step(targets=((1, -20.0, 0.01),))
    assert cmd.yaw_rate_radps < 0 and cmd.vx_mps == 0.0
    assert cmd.heading_error_deg == -20.0 and cmd.target_id == 1


def test_align_to_approach_within_threshold_then_speed_follows_dronet() -> None:
    sim = Sim(align_deg=1.0, approach_vx_mps=0.8, speed_alpha=1.0, heading_slowdown_deg=10.0)
    sim.step(targets=((1, 5.0, 0.01),))
    assert sim.step(targets=((1, 1.5, 0.01),)).state == "align"
    cmd = sim.step(targets=((1, 0.5, 0.01),), p=0.25)
    assert cmd.state == "approach"
    # (1 − p)·v_max·(1 − |err|/slowdown)
    assert cmd.vx_mps == pytest.approx(0.75 * 0.8 * (1 - 0.5 / 10.0))


def test_approach_drifts_sideways_by_dronet_steering_times_probability() -> None:
    sim = Sim(align_deg=1.0, approach_steer_mps=1.0, drift_hold_m=0.0)
    sim.step(targets=((1, 0.0, 0.01),))
    cmd = sim.step(targets=((1, 0.0, 0.01),), p=0.4, steer=0.5)
    assert cmd.state == "approach" and cmd.vy_mps == pytest.approx(1.0 * 0.4 * 0.5)  # left, away from the body
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.4, steer=-0.5).vy_mps == pytest.approx(-0.2)
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.0, steer=0.3).vy_mps == 0.0  # nothing ahead: no drift
    off = Sim(align_deg=1.0, approach_steer_mps=0.0)
    off.step(targets=((1, 0.0, 0.01),))
    assert off.step(targets=((1, 0.0, 0.01),), p=0.4, steer=0.5).vy_mps == 0.0
    # Aligning, the UAV turns in place: no drift.
    sim = Sim(align_deg=1.0, approach_steer_mps=1.0)
    assert sim.step(targets=((1, 20.0, 0.01),), p=0.4, steer=0.5).vy_mps == 0.0


def test_approach_drift_is_held_and_fades_over_drift_hold_m() -> None:
    # An obstacle read ahead-left (p 0.4, steering -0.5: drift right) then slides out of view (p 0): the drift
    # goes on until the UAV has flown drift_hold_m (at 0.8 m/s, 1 m is 1.25 s: 37 frames at 30 Hz).
    sim = Sim(align_deg=1.0, approach_steer_mps=1.0, drift_hold_m=1.0, approach_vx_mps=0.8, speed_alpha=1.0)
    sim.step(targets=((1, 0.0, 0.01),))
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.4, steer=-0.5).vy_mps == pytest.approx(-0.2)
    drifts = [sim.step(targets=((1, 0.0, 0.01),), p=0.0, steer=0.1).vy_mps for _ in range(60)]
    held = sum(d == pytest.approx(-0.2) for d in drifts)
    assert 30 <= held <= 40 and drifts[:held] == [pytest.approx(-0.2)] * held and set(drifts[held:]) == {0.0}
    # After the hold a new reading counts as it is; one on the other side replaces the memory at once.
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.2, steer=-0.5).vy_mps == pytest.approx(-0.1)
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.2, steer=0.5).vy_mps == pytest.approx(0.1)
    # A realign ends the approach and its memory.
    sim.step(targets=((1, 20.0, 0.01),), p=0.4, steer=-0.5)
    sim.run(60, targets=((1, 0.0, 0.01),))
    assert sim.ctl.state == "approach" and sim.step(targets=((1, 0.0, 0.01),)).vy_mps == 0.0


def test_approach_speed_is_low_pass_filtered() -> None:
    sim = Sim(speed_alpha=0.3, approach_vx_mps=0.8)
    sim.step(targets=((1, 0.0, 0.01),))
    speeds = [sim.step(targets=((1, 0.0, 0.01),)).vx_mps for _ in range(30)]
    assert speeds[0] == pytest.approx(0.3 * 0.8)  # one nominal period: new = (1 − α)·0 + α·target
    assert all(b > a for a, b in zip(speeds, speeds[1:], strict=False))
    assert speeds[-1] == pytest.approx(0.8, abs=1e-3)


def test_approach_realigns_on_large_error() -> None:
    sim = Sim(realign_deg=8.0)
    sim.run(2, targets=((1, 0.0, 0.01),))
    assert sim.ctl.state == "approach"
    assert sim.step(targets=((1, 5.0, 0.01),)).state == "approach"
    assert sim.step(targets=((1, 9.0, 0.01),)).state == "align"


def test_target_lost_coasts_then_searches() -> None:
    # Lost in the approach (the UGV slipping under C1): straight on at the approach speed, slowed only by p_coll,
    # not by the last heading error, for coast_s; then search. Lost while aligning: search after target_lost_s.
    sim = Sim(target_lost_s=0.5, coast_s=1.0, speed_alpha=1.0, approach_vx_mps=0.8, heading_slowdown_deg=10.0)
    sim.run(3, targets=((1, 0.0, 0.01),))
    assert sim.step(targets=((1, 5.0, 0.01),)).vx_mps == pytest.approx(0.8 * 0.5)
    cmd = sim.step(p=0.25)
    assert cmd.state == "approach" and cmd.reason == "target lost"
    assert cmd.vx_mps == pytest.approx(0.75 * 0.8) and cmd.yaw_rate_radps == 0.0
    assert sim.run(int(0.9 / DT) - 1).state == "approach"  # 0.9 s lost: still coasting
    assert sim.run(int(0.2 / DT)).state == "search"
    sim = Sim(target_lost_s=0.5, coast_s=1.0, align_deg=1.0)
    sim.run(3, targets=((1, 5.0, 0.01),))
    assert sim.ctl.state == "align"
    assert sim.run(int(0.6 / DT)).state == "search"


def test_a_target_lost_behind_an_alarm_is_looked_for_by_side_stepping() -> None:
    # Aligning on a far UGV that goes behind a box DroNet sees: the loss is taken as hidden, an avoid side-steps
    # (towards DroNet's free side) until the alarm clears; then align, and search only if it is still not seen.
    kw = dict(target_lost_s=0.5, align_deg=1.0, avoid_enter_prob=0.7, avoid_exit_prob=0.4, avoid_clear_s=0.2)
    sim = Sim(**kw)
    sim.run(3, targets=((1, 5.0, 0.01),), p=0.9)
    cmd = sim.run(int(0.6 / DT), p=0.9, steer=-0.4)
    assert cmd.state == "avoid" and cmd.vy_mps < 0.0 and cmd.vx_mps == pytest.approx(0.0)
    sim.run(int(1.5 / DT), p=0.0)  # the hold ends as the side-step flies on, then avoid_clear_s
    assert sim.step(targets=((1, 5.0, 0.01),)).state == "align"
    # No alarm: a plain loss is searched for; the option off: every loss is.
    for overrides, p in (({}, 0.0), ({"avoid_when_lost": False}, 0.9)):
        sim = Sim(**{**kw, **overrides})
        sim.run(3, targets=((1, 5.0, 0.01),), p=p)
        assert sim.run(int(0.6 / DT), p=p).state == "search"
    # Near the target the UGV is what DroNet sees: a loss there is no hidden target.
    sim = Sim(**{**kw, "near_target_area": 0.05})
    sim.run(3, targets=((1, 5.0, 0.06),), p=0.9)
    assert sim.run(int(0.6 / DT), p=0.9).state == "search"


def test_avoid_when_collision_likely_then_resume() -> None:
    # alarm_hold_m off: the resume here is on DroNet's reading alone (the hold has its own test).
    sim = Sim(avoid_enter_prob=0.7, avoid_exit_prob=0.4, avoid_clear_s=0.2, avoid_vy_mps=0.3, alarm_hold_m=0.0)
    sim.run(3, targets=((1, 0.0, 0.01),))
    cmd = sim.step(targets=((1, 0.0, 0.01),), p=0.9, steer=-0.5)
    assert cmd.state == "avoid"
    assert cmd.vy_mps == pytest.approx(-0.3) and cmd.vx_mps < 0.3  # side-step right, forward speed decays
    assert sim.step(targets=((1, 5.0, 0.01),), p=0.9, steer=-0.5).yaw_rate_radps > 0  # still facing the target
    assert sim.step(p=0.9, steer=-0.5).yaw_rate_radps < 0  # target out of view: yaw with the steering
    assert sim.run(20, targets=((1, 0.0, 0.01),), p=0.5).state == "avoid"  # hysteresis: not yet clear
    cmd = sim.run(3, targets=((1, 0.0, 0.01),), p=0.1)
    assert cmd.state == "avoid"  # clear for less than avoid_clear_s
    assert sim.run(10, targets=((1, 0.0, 0.01),), p=0.1).state in ("align", "approach")


def test_avoid_keeps_its_side_until_the_steering_clearly_turns() -> None:
    sim = Sim(avoid_enter_prob=0.7, avoid_vy_mps=0.3, avoid_flip_steer=0.3, avoid_timeout_s=60.0)
    sim.run(3, targets=((1, 0.0, 0.01),))
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.9, steer=0.2).vy_mps == pytest.approx(0.3)  # left, as steered
    for steer in (-0.1, 0.08, -0.2, 0.0, -0.29):  # steering ≈ 0 between two obstacles: no back and forth
        assert sim.step(targets=((1, 0.0, 0.01),), p=0.95, steer=steer).vy_mps == pytest.approx(0.3)
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.95, steer=-0.5).vy_mps == pytest.approx(-0.3)  # clearly right
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.95, steer=0.2).vy_mps == pytest.approx(-0.3)
    sim.run(40, targets=((1, 0.0, 0.01),), p=0.0)  # clear: back to the approach
    sim.run(3, targets=((1, 0.0, 0.01),))
    # An avoid soon after keeps the last one's side (avoid_side_keep_s) ...
    assert sim.run(2, targets=((1, 0.0, 0.01),), p=0.9, steer=0.1).vy_mps == pytest.approx(-0.3)
    # ... one after a longer clear spell chooses afresh from the steering.
    sim.run(int(3.0 / DT), targets=((1, 0.0, 0.01),), p=0.0)
    sim.run(int(sim.ctl.s.avoid_side_keep_s / DT), targets=((1, 0.0, 0.01),))
    assert sim.run(2, targets=((1, 0.0, 0.01),), p=0.9, steer=0.1).vy_mps == pytest.approx(0.3)
    # The default keeps the side for the whole avoid, however the steering swings.
    sim = Sim(avoid_enter_prob=0.7, avoid_vy_mps=0.3, avoid_timeout_s=60.0)
    sim.run(3, targets=((1, 0.0, 0.01),))
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.9, steer=-0.2).vy_mps == pytest.approx(-0.3)
    assert sim.step(targets=((1, 0.0, 0.01),), p=0.9, steer=0.9).vy_mps == pytest.approx(-0.3)


def test_near_the_target_an_alarm_slows_the_approach_but_does_not_stop_it() -> None:
    # Once the locked UGV's box has been near_target_area big, p_coll is taken for that UGV: no avoid, and the
    # forward speed never drops below near_min_vx_mps, also while coasting with the UGV under C1.
    sim = Sim(near_target_area=0.1, near_min_vx_mps=0.3, speed_alpha=1.0, approach_vx_mps=0.8)
    sim.run(3, targets=((1, 0.0, 0.05),))
    assert sim.step(targets=((1, 0.0, 0.05),), p=0.9).state == "avoid"  # still far: avoid as before
    sim = Sim(near_target_area=0.1, near_min_vx_mps=0.3, speed_alpha=1.0, approach_vx_mps=0.8)
    sim.run(3, targets=((1, 0.0, 0.12),))
    sim.step(targets=((1, 0.0, 0.08, True),))  # cut by the bottom edge: the box shrinks, the peak stays
    cmd = sim.step(targets=((1, 0.0, 0.08, True),), p=0.95)
    assert cmd.state == "approach" and cmd.vx_mps == pytest.approx(0.3)
    assert sim.step(targets=((1, 0.0, 0.08, True),), p=0.5).vx_mps == pytest.approx(0.4)  # (1 - p) x 0.8 is more
    cmd = sim.step(p=0.95)  # the UGV under C1: coast on
    assert cmd.reason == "target lost" and cmd.vx_mps == pytest.approx(0.3)
    # A different UGV starts afresh: its box has not been big yet (taken once the coast is over).
    cmd = sim.run(int(3.0 / DT), targets=((2, 0.0, 0.02),))
    assert cmd.state == "approach" and cmd.target_id == 2
    assert sim.step(targets=((2, 0.0, 0.02),), p=0.95).state == "avoid"


def test_an_alarm_is_held_until_the_uav_has_moved_or_turned() -> None:
    # Aligning (standing still) in front of a box: DroNet reads p 0.9, then 0.0 as the box comes too near to see.
    kw = dict(avoid_enter_prob=0.7, avoid_clear_s=0.2, avoid_vy_mps=0.3, alarm_hold_m=0.3, speed_alpha=1.0)
    sim = Sim(**kw)
    sim.run(3, targets=((1, 3.0, 0.02),), p=0.9)
    cmd = sim.run(3, targets=((1, 0.0, 0.02),), p=0.0)
    assert cmd.state == "avoid" and cmd.vx_mps == pytest.approx(0.0)  # the approach saw the held alarm
    # Side-stepping at 0.3 m/s: clear once 0.3 m are flown (about 1 s), then avoid_clear_s.
    cmds = [sim.step(targets=((1, 0.0, 0.02),)) for _ in range(int(2.0 / DT))]
    assert max(c.vx_mps for c in cmds[: int(0.8 / DT)]) < 0.1  # nothing forward while it is held
    assert cmds[-1].state == "approach" and cmds[-1].vx_mps == pytest.approx(0.8)
    # A turn away from the alarm's direction ends the hold too.
    for off_deg, turns in ((60.0, True), (3.0, False)):
        sim = Sim(**{**kw, "alarm_hold_m": 5.0, "alarm_hold_yaw_deg": 20.0})  # only a turn can end it here
        sim.step(targets=((1, off_deg, 0.02),), p=0.9)
        sim.run(30, targets=((1, off_deg, 0.02),))  # aligning on a target this far off: the UAV turns for 1 s
        states = {sim.step(targets=((1, 0.0, 0.02),)).state for _ in range(10)}
        assert states == ({"approach"} if turns else {"approach", "avoid"})  # held: one approach step, then avoid
    # Off: the approach goes on DroNet's reading alone.
    sim = Sim(**{**kw, "alarm_hold_m": 0.0})
    sim.run(3, targets=((1, 3.0, 0.02),), p=0.9)
    assert sim.run(3, targets=((1, 0.0, 0.02),), p=0.0).state == "approach"


def test_a_far_target_is_approached_faster() -> None:
    # Below far_target_area the cap is approach_far_vx_mps; DroNet's (1 - p) and the heading slowdown still apply.
    kw = dict(speed_alpha=1.0, approach_vx_mps=0.8, approach_far_vx_mps=1.0, far_target_area=0.01)
    sim = Sim(**kw)
    sim.run(3, targets=((1, 0.0, 0.005),))
    assert sim.step(targets=((1, 0.0, 0.005),)).vx_mps == pytest.approx(1.0)
    assert sim.step(targets=((1, 0.0, 0.005),), p=0.5).vx_mps == pytest.approx(0.5)
    assert sim.step(targets=((1, 0.0, 0.02),)).vx_mps == pytest.approx(0.8)  # closer: the usual cap
    assert sim.step(targets=((1, 5.0, 0.005),)).vx_mps == pytest.approx(0.5)  # half the speed at half the slowdown
    sim = Sim(**{**kw, "approach_far_vx_mps": 0.8})  # equal caps: the rule is off
    sim.run(3, targets=((1, 0.0, 0.005),))
    assert sim.step(targets=((1, 0.0, 0.005),)).vx_mps == pytest.approx(0.8)


def test_avoid_times_out_to_abort_then_search() -> None:
    sim = Sim(avoid_timeout_s=0.5, abort_climb_s=0.5, abort_climb_mps=0.3)
    sim.run(3, targets=((1, 0.0, 0.01),))
    sim.step(targets=((1, 0.0, 0.01),), p=0.95)
    cmd = sim.run(20, targets=((1, 0.0, 0.01),), p=0.95)
    assert cmd.state == "abort" and cmd.vz_mps == pytest.approx(0.3) and cmd.vx_mps == 0.0
    assert sim.run(20).state == "search"


def test_land_needs_consecutive_confirmations_and_centres() -> None:
    sim = Sim(pad_confirm_frames=3, centre_kp=1.0, centre_ki=0.0, centre_tolerance=0.2, descent_mps=0.3)
    sim.run(3, targets=((1, 0.0, 0.01),))
    seen = pad(0, visible=True, ox=0.5, oy=-0.5)
    assert sim.step(landing=seen).state == "approach"
    assert sim.step(landing=seen).state == "approach"
    cmd = sim.step(landing=seen)
    assert cmd.state == "land"
    # pad ahead (image up) and right (image +x): forward, rightward (−y), no descent until centred
    assert cmd.vx_mps == pytest.approx(0.5) and cmd.vy_mps == pytest.approx(-0.5) and cmd.vz_mps == 0.0
    cmd = sim.step(landing=pad(sim.seq + 1, visible=True, ox=0.05, oy=0.1))
    assert cmd.vz_mps == pytest.approx(-0.3)
    assert cmd.frame_seq == sim.seq  # a landing command comes from the C2 frame


def test_land_aborts_on_an_obstacle_before_the_final_descent() -> None:
    sim = Sim(pad_confirm_frames=1, land_abort_prob=0.7)
    sim.step(landing=pad(0, visible=True))
    assert sim.step(landing=pad(0, visible=True), p=0.7).state == "land"  # not above the threshold
    sim.step(landing=pad(0, visible=True))
    assert sim.step(landing=pad(0, visible=True), p=0.8).state == "abort"


def test_land_final_descent_then_landed() -> None:
    sim = Sim(
        pad_confirm_frames=1,
        land_climb_prob=0.7,
        touchdown_pad_size=0.6,
        touchdown_s=0.5,
        centre_kp=1.0,
        centre_ki=0.0,
        descent_mps=0.3,
        touchdown_mps=0.4,
        touchdown_hold="last",
    )
    sim.step(landing=pad(0, visible=True))
    assert sim.ctl.state == "land"
    sim.step(landing=pad(0, visible=True, size=0.7, oy=-0.1))  # centred and big: the final descent starts
    blocked = sim.step(landing=pad(0, visible=True, size=0.8, oy=-0.1), p=0.99)
    assert blocked.state == "land" and blocked.vz_mps > 0.0  # no abort: it climbs clear (land_climb_prob)
    sim.step(landing=pad(0, visible=True, size=0.8, oy=-0.1))  # clear again: the final descent starts over
    cmd = sim.run(10)  # the pad no longer seen (too close): no abort
    assert cmd.state == "land" and cmd.vz_mps == pytest.approx(-0.4) and cmd.vx_mps == pytest.approx(0.1)
    cmd = sim.run(6)
    assert cmd.state == "landed" and (cmd.vx_mps, cmd.vy_mps, cmd.vz_mps, cmd.yaw_rate_radps) == (0, 0, 0, 0)
    assert sim.run(5, send=()).state == "landed"  # terminal, even with no inputs


@pytest.mark.parametrize("hold", ["integral", "last"])
def test_final_descent_flies_the_integral_term_blind(hold: str) -> None:
    """Blind in the final descent, the UAV flies the PI's integral (its UGV-velocity estimate), not the last
    proportional answer to an offset read off a pad that overflows C2 — unless told to hold the last command."""
    sim = Sim(
        pad_confirm_frames=1,
        touchdown_pad_size=0.6,
        centre_kp=1.5,
        centre_ki=1.0,
        centre_tolerance=0.25,
        touchdown_hold=hold,
    )
    for _ in range(30):  # a pad creeping ahead (image up) for a second: the integral builds up
        sim.step(landing=pad(0, visible=True, size=0.3, oy=-0.1))
    sim.step(landing=pad(0, visible=True, size=0.9, oy=-0.2))  # big: the final descent starts on a jumpy offset
    ix = sim.ctl._integral[0]
    cmd = sim.step()  # too close to see
    assert cmd.state == "land" and cmd.vz_mps < 0.0
    want = 1.0 * ix if hold == "integral" else 1.5 * 0.2 + 1.0 * ix
    assert cmd.vx_mps == pytest.approx(want) and cmd.vy_mps == pytest.approx(0.0)
    assert ix == pytest.approx(31 * DT * 0.1 + DT * 0.1, rel=0.05)


def test_land_climbs_clear_of_an_obstacle_then_descends_again() -> None:
    sim = Sim(pad_confirm_frames=1, land_climb_prob=0.7, abort_climb_mps=0.3, avoid_vy_mps=0.3, centre_kp=1.0)
    sim.step(landing=pad(0, visible=True))
    assert sim.ctl.state == "land"
    # The pad ahead-left would pull the UAV forward; blocked, it climbs, goes nowhere forward, sidesteps right.
    cmd = sim.step(landing=pad(0, visible=True, ox=-0.1, oy=-0.2), p=0.9, steer=-0.8)
    assert cmd.state == "land" and cmd.vz_mps == pytest.approx(0.3) and cmd.vx_mps <= 0.0
    assert cmd.vy_mps == pytest.approx(-0.3) and "climbing clear" in cmd.reason
    cmd = sim.step(landing=pad(0, visible=True, ox=0.0, oy=0.0), p=0.1)  # clear and centred: descend again
    assert cmd.state == "land" and cmd.vz_mps < 0.0


@pytest.mark.parametrize("windup", ["clamp", "limit", "none"])
def test_centring_integral_does_not_wind_up_while_saturated(windup: str) -> None:
    """A pad far to the side saturates the sideways limit for two seconds, then the UAV overshoots it. The old
    integral ("none") had grown to 1.8 and kept pushing away at the limit; capped, it pulls back."""
    sim = Sim(pad_confirm_frames=1, centre_kp=1.5, centre_ki=1.0, max_vy_mps=0.5, centre_windup=windup)
    for _ in range(60):
        cmd = sim.step(landing=pad(0, visible=True, ox=-0.9))  # pad to the left (image −x): fly +y, saturated
        assert cmd.vy_mps == pytest.approx(0.5)
    iy = sim.ctl._integral[1]
    want = {"clamp": 0.5, "limit": 0.0, "none": 60 * DT * 0.9}[windup]  # limit: 1.5·0.9 alone saturates
    assert iy == pytest.approx(want, abs=0.08)
    past = sim.step(landing=pad(0, visible=True, ox=0.3)).vy_mps  # now to the right of the pad
    assert past == pytest.approx({"clamp": 0.05, "limit": -0.45, "none": 0.5}[windup], abs=0.03)
    # A steady small offset (a UGV moving sideways) still integrates up.
    for _ in range(300):
        sim.step(landing=pad(0, visible=True, ox=-0.1))
    assert sim.ctl._integral[1] > 0.3
    assert sim.ctl._integral[1] <= 0.5 + 1e-9 or windup == "none"


def test_land_pad_lost_aborts() -> None:
    sim = Sim(pad_confirm_frames=1, pad_lost_s=0.3)
    sim.step(landing=pad(0, visible=True))
    cmd = sim.step()
    assert cmd.state == "land" and cmd.vz_mps == 0.0  # never descends blind
    assert sim.run(12).state == "abort"


def test_failsafe_hovers_within_stale_age_and_names_the_input() -> None:
    sim = Sim(stale_age_s=0.3)
    sim.run(5, targets=((1, 0.0, 0.01),))
    t_good = sim.t
    states = []
    for _ in range(15):
        cmd = sim.step(send=("heading", "landing"))  # collision stops
        states.append((sim.t - t_good, cmd))
    for age, cmd in states:
        if age > 0.3 + 1e-9:
            assert cmd.state == "hover" and "collision" in cmd.reason
            assert (cmd.vx_mps, cmd.vy_mps, cmd.vz_mps, cmd.yaw_rate_radps) == (0, 0, 0, 0)
        else:
            assert cmd.state != "hover"
    # back to fresh → resumes, re-acquiring the heading before moving forward again
    assert sim.step(targets=((1, 5.0, 0.01),)).state == "align"  # would stay approach at 5° (realign 8°)


def test_invalid_input_does_not_refresh() -> None:
    sim = Sim(stale_age_s=0.3)
    sim.run(3, targets=((1, 0.0, 0.01),))
    for _ in range(12):
        sim.t += DT
        sim.seq += 1
        cmd = sim.ctl.update(sim.t, heading(sim.seq, (1, 0.0, 0.01), valid=False), coll(sim.seq), pad(sim.seq))
    assert cmd.state == "hover" and cmd.reason.startswith("heading invalid")


def test_never_received_is_hover() -> None:
    cmd = Controller(ControllerSettings()).update(1.0, None, coll(1), pad(1))
    assert cmd.state == "hover" and cmd.reason == "heading never received"


def test_required_inputs_are_configurable() -> None:
    sim = Sim(require=["heading", "collision"])
    assert sim.step(send=("heading", "collision")).state == "search"


def test_disabled_is_a_hover_hold() -> None:
    sim = Sim()
    sim.run(3, targets=((1, 10.0, 0.01),))
    sim.ctl.configure(msgspec.structs.replace(sim.s, enabled=False))
    cmd = sim.step(targets=((1, 10.0, 0.01),))
    assert cmd.state == "hover" and cmd.reason == "disabled by config" and cmd.yaw_rate_radps == 0.0


def test_limits_on_every_output() -> None:
    sim = Sim(
        max_yaw_rate_radps=0.2,
        max_vx_mps=0.1,
        max_vy_mps=0.05,
        max_vz_mps=0.1,
        approach_vx_mps=2.0,
        speed_alpha=1.0,
        avoid_vy_mps=1.0,
        avoid_yaw_gain=5.0,
        pad_confirm_frames=1,
        centre_kp=10.0,
        descent_mps=1.0,
        centre_tolerance=1.0,
        yaw_kp=20.0,
        alarm_hold_m=0.0,  # at 0.05 m/s sideways the hold would keep the avoid for 6 s
    )
    cmds = [
        sim.step(targets=((1, 90.0, 0.01),)),
        sim.run(3, targets=((1, 0.0, 0.01),)),
        sim.step(targets=((1, 0.0, 0.01),), p=0.9, steer=1.0),
    ]
    sim.run(30, targets=((1, 0.0, 0.01),))
    cmds.append(sim.step(landing=pad(0, visible=True, ox=-1.0, oy=-1.0)))
    assert [c.state for c in cmds] == ["align", "approach", "avoid", "land"]
    for c in cmds:
        assert abs(c.yaw_rate_radps) <= 0.2 and abs(c.vx_mps) <= 0.1
        assert abs(c.vy_mps) <= 0.05 and abs(c.vz_mps) <= 0.1
    assert cmds[0].yaw_rate_radps == pytest.approx(0.2) and cmds[3].vz_mps == pytest.approx(-0.1)


def test_target_nearest_with_hysteresis() -> None:
    sim = Sim(switch_margin=0.25)
    assert sim.step(targets=((1, 10.0, 0.02), (2, -10.0, 0.01))).target_id == 1
    assert sim.step(targets=((1, 10.0, 0.02), (2, -10.0, 0.024))).target_id == 1  # within the margin: keep
    assert sim.step(targets=((1, 10.0, 0.02), (2, -10.0, 0.03))).target_id == 2
    assert sim.step(targets=((1, 10.0, 0.02),)).target_id == 1  # locked one gone: nearest again


def test_a_target_slipping_out_of_view_is_coasted_to_before_another_is_taken() -> None:
    sim = Sim(coast_s=1.0, speed_alpha=1.0, approach_vx_mps=0.8)
    sim.run(3, targets=((1, 0.0, 0.08), (2, 20.0, 0.01)))
    assert sim.ctl.state == "approach"
    cmd = sim.step(targets=((2, 20.0, 0.01),))  # 1 gone (under the UAV), 2 still in view
    assert cmd.state == "approach" and cmd.reason == "target lost" and cmd.vx_mps == pytest.approx(0.8)
    assert sim.run(int(0.8 / DT), targets=((2, 20.0, 0.01),)).state == "approach"
    cmd = sim.run(int(0.4 / DT), targets=((2, 20.0, 0.01),))  # coast_s over: the other UGV, aligned on first
    assert cmd.state == "align" and cmd.target_id == 2


def test_a_box_at_the_frame_edge_never_takes_over_from_one_in_view() -> None:
    sim = Sim(switch_margin=0.25)
    # No lock yet: the box fully in view wins over a bigger one cut by the edge (maybe a near obstacle).
    assert sim.step(targets=((1, 5.0, 0.01), (2, -22.0, 0.05, True))).target_id == 1
    assert sim.step(targets=((1, 5.0, 0.01), (2, -22.0, 0.05, True))).target_id == 1  # and it stays
    assert sim.step(targets=((2, -22.0, 0.05, True),)).target_id == 2  # the only one: taken
    # Locked on a UGV now cut off at the bottom (slipping under C1): kept against a small one far off.
    sim = Sim(switch_margin=0.25)
    sim.step(targets=((1, 0.0, 0.05),))
    assert sim.step(targets=((1, 0.0, 0.08, True), (3, 4.0, 0.01))).target_id == 1
    assert sim.step(targets=((1, 0.0, 0.08, True), (3, 4.0, 0.2))).target_id == 3  # much bigger and in view


def test_a_locked_box_cut_by_the_edge_is_measured_by_its_largest() -> None:
    # The UGV being approached slips out of the bottom of C1 and its box shrinks: a second UGV further off must
    # beat its largest box, not the shrinking one, to take over (seed 240074).
    sim = Sim(switch_margin=0.25)
    assert sim.step(targets=((1, 0.0, 0.16), (2, -20.0, 0.09))).target_id == 1
    assert sim.step(targets=((1, 0.0, 0.08, True), (2, -20.0, 0.11))).target_id == 1
    assert sim.step(targets=((1, 0.0, 0.08, True), (2, -20.0, 0.21))).target_id == 2  # beyond 1.25 x 0.16
    # A box fully in view is measured as it is: a UGV driving away is overtaken as before.
    sim = Sim(switch_margin=0.25)
    sim.step(targets=((1, 0.0, 0.16), (2, -20.0, 0.09)))
    assert sim.step(targets=((1, 0.0, 0.08), (2, -20.0, 0.11))).target_id == 2


def test_confident_tracks_rank_before_bigger_doubtful_ones() -> None:
    # A near dark box scored ~0.6 beside a UGV at ~0.93 (seed 240051): the UGV is the target, even cut by the edge.
    sim = Sim(switch_margin=0.25)
    assert sim.step(targets=((1, 5.0, 0.03, False, 0.93), (2, -12.0, 0.11, False, 0.6))).target_id == 1
    assert sim.step(targets=((1, 5.0, 0.03, True, 0.93), (2, -12.0, 0.11, False, 0.6))).target_id == 1
    assert sim.step(targets=((2, -12.0, 0.11, False, 0.6),)).target_id == 2  # the only one: taken
    # 0 turns the rank off: placement and size alone, the old rule.
    sim = Sim(switch_margin=0.25, target_confidence=0.0)
    assert sim.step(targets=((1, 5.0, 0.03, False, 0.93), (2, -12.0, 0.11, False, 0.6))).target_id == 2


def test_a_new_target_is_aligned_on_before_the_approach_goes_on() -> None:
    sim = Sim(switch_margin=0.25)
    sim.run(3, targets=((1, 0.0, 0.02),))
    assert sim.ctl.state == "approach"
    cmd = sim.step(targets=((1, 0.0, 0.02), (2, 3.0, 0.05)))  # 2 is much nearer: switch, within realign_deg
    assert cmd.target_id == 2 and cmd.state == "align"


def test_target_by_track_id() -> None:
    sim = Sim(target="track", target_track_id=7)
    cmd = sim.step(targets=((3, 10.0, 0.05), (7, -4.0, 0.01)))
    assert cmd.target_id == 7 and cmd.heading_error_deg == -4.0
    assert sim.step(targets=((3, 10.0, 0.05),)).reason == "target lost"


def test_every_command_carries_its_frame_seq() -> None:
    sim = Sim()
    for _ in range(5):
        assert sim.step(targets=((1, 3.0, 0.01),)).frame_seq == sim.seq


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"stale_age_s": 0.0}, "stale_age_s"),
        ({"max_yaw_rate_radps": float("nan")}, "max_yaw_rate_radps"),
        ({"avoid_exit_prob": 0.9}, "avoid_exit_prob"),
        ({"target": "track"}, "target_track_id"),
        ({"speed_alpha": 0.0}, "speed_alpha"),
        ({"bogus": 1}, "bogus"),
    ],
)
def test_settings_refuse_bad_values(changes: dict[str, object], needle: str) -> None:
    with pytest.raises(msgspec.ValidationError, match=needle):
        msgspec.convert(changes, ControllerSettings)


def test_crossing_target_is_tracked_without_lag() -> None:
    """A target whose bearing drifts at a constant rate: P alone lags by rate/kp; PI + feed-forward catch up."""

    def final_error(**gains: float) -> float:
        sim = Sim(speed_alpha=1.0, **gains)  # type: ignore[arg-type]
        bearing, yaw, err = 0.0, 0.0, 0.0
        for _ in range(300):  # 10 s; the UAV's yaw follows its command exactly in this toy plant
            bearing += math.radians(6.0) * DT  # 6 °/s
            err = math.degrees(bearing - yaw)
            cmd = sim.step(targets=((1, err, 0.01),))
            yaw += cmd.yaw_rate_radps * DT
        return abs(err)

    lag_p = final_error(yaw_kp=2.0, yaw_ki=0.0, yaw_ff=0.0)
    assert lag_p == pytest.approx(6.0 / 2.0, rel=0.1)  # rate / kp
    assert final_error(yaw_kp=2.0, yaw_ki=1.0, yaw_ff=0.0) < 0.2
    assert final_error(yaw_kp=2.0, yaw_ki=0.0, yaw_ff=1.0) < 0.2


def test_lead_keeps_up_with_a_ramping_bearing_rate() -> None:
    """A UGV crossing ahead of an approaching UAV: its bearing rate ramps up. With the airframe's yaw lag and 10 Hz
    headings, the rate feed-forward alone trails the ramp; extrapolating the rate over the lag (bearing_lead_s)
    removes most of that error."""

    def mean_error(lead: float) -> float:
        sim = Sim(speed_alpha=1.0, yaw_kp=1.0, yaw_ff=1.0, bearing_lead_s=lead, response_tau_s=0.25)
        bearing, yaw, rate, errs = 0.0, 0.0, 0.0, []
        for k in range(120):  # 4 s at 30 Hz; a heading every third step (10 Hz)
            rate_target = math.radians(4.0) * (k * DT)  # the bearing rate ramps at 4 °/s²
            bearing += rate_target * DT
            err = math.degrees(bearing - yaw)
            cmd = sim.step(targets=((1, err, 0.01),), send=("heading", "collision", "landing") if k % 3 == 0 else ())
            rate += (cmd.yaw_rate_radps - rate) * (1.0 - math.exp(-DT / 0.25))  # first-order airframe
            yaw += rate * DT
            if k >= 60:
                errs.append(abs(err))
        return sum(errs) / len(errs)

    without, with_lead = mean_error(0.0), mean_error(0.3)
    assert with_lead < 0.6 * without


def test_no_lead_on_a_slow_heading_stream() -> None:
    """Headings 0.25 s apart (4 Hz): the lead is off, and the yaw commands are those of bearing_lead_s = 0."""

    def commands(lead: float, max_gap: float = 0.15) -> list[float]:
        sim = Sim(yaw_kp=1.0, yaw_ff=1.0, bearing_lead_s=lead, bearing_lead_max_gap_s=max_gap)
        out = []
        for k in range(60):
            err = 0.05 * k * k  # a ramping error
            send = ("heading", "collision", "landing") if k % 7 == 0 else ("collision", "landing")
            out.append(sim.step(targets=((1, err, 0.01),), send=send).yaw_rate_radps)
        return out

    assert commands(0.3) == commands(0.0)
    assert commands(0.3, max_gap=0.3) != commands(0.0)  # allowed at that gap, the lead does act
