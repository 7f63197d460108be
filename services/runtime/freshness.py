"""Tracks when each input last arrived and how often, so outputs can be marked invalid when inputs are stale."""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas.messages import InputStatus


@dataclass
class _Input:
    max_age_s: float
    last_s: float | None = None
    rate_hz: float = 0.0
    count: int = 0


@dataclass
class Freshness:
    inputs: dict[str, _Input] = field(default_factory=dict)

    def track(self, name: str, max_age_s: float) -> None:
        self.inputs[name] = _Input(max_age_s)

    def seen(self, name: str, now_s: float) -> None:
        item = self.inputs[name]
        if item.last_s is not None:
            dt = now_s - item.last_s
            if dt > 0:
                # Exponential average of the instantaneous rate; smooth enough for a status line.
                inst = 1.0 / dt
                item.rate_hz = inst if item.count < 2 else 0.8 * item.rate_hz + 0.2 * inst
        item.last_s = now_s
        item.count += 1

    def age(self, name: str, now_s: float) -> float | None:
        last = self.inputs[name].last_s
        return None if last is None else now_s - last

    def fresh(self, name: str, now_s: float) -> bool:
        age = self.age(name, now_s)
        return age is not None and age <= self.inputs[name].max_age_s

    def all_fresh(self, now_s: float) -> bool:
        return all(self.fresh(n, now_s) for n in self.inputs)

    def stale(self, now_s: float) -> list[str]:
        return [n for n in self.inputs if not self.fresh(n, now_s)]

    def report(self, now_s: float) -> dict[str, InputStatus]:
        out = {}
        for name, item in self.inputs.items():
            age = self.age(name, now_s)
            out[name] = InputStatus(
                age_s=-1.0 if age is None else min(age, 1e9),
                rate_hz=min(item.rate_hz, 1e6),
                fresh=self.fresh(name, now_s),
            )
        return out
