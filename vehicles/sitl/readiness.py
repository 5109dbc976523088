"""When a fleet is ready to fly: every vehicle's telemetry says it could arm in GUIDED.

Sans-IO: telemetry samples in (``handle``), a verdict per vehicle out (``reason``: None
when ready, else a sentence). A vehicle is ready when its vehicle agent reports the
autopilot link up, a 3D GPS fix, a valid home (ArduCopter sets home once its EKF has an
absolute position, the condition of GUIDED arming; SITL takes ~40 s of simulated time)
and, where the autopilot reports them (SYS_STATUS), passing prearm checks. The last
"PreArm: ..." text the autopilot sent goes with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

from fabric.messages import Gps, Home, Status, Telemetry

TOPICS = ("status", "gps", "home")


@dataclass
class VehicleView:
    status: Status | None = None
    gps: Gps | None = None
    home: Home | None = None
    prearm_text: str = ""

    def reason(self) -> str | None:
        """Why this vehicle is not ready to arm yet, or None."""
        st = self.status
        if st is None:
            return "no status from its vehicle agent yet"
        if st.link != "ok":
            return "the vehicle agent has no autopilot link yet"
        if self.gps is None or self.gps.fix_type < 3:
            fix = self.gps.fix_type if self.gps is not None else "unknown"
            return f"no 3D GPS fix yet (fix type {fix})" + self._said()
        if self.home is None or not self.home.valid:
            return "no home yet: the EKF has no position" + self._said()
        if st.prearm_ok is False:
            return "prearm checks failing" + self._said()
        return None

    def _said(self) -> str:
        return f' (autopilot: "{self.prearm_text}")' if self.prearm_text else ""


class Readiness:
    """The readiness of the vehicles ``ids``, folded from their telemetry."""

    def __init__(self, ids: list[str]) -> None:
        self.views = {vid: VehicleView() for vid in ids}
        self.ready_at: dict[str, float] = {}

    def handle(self, vehicle: str, topic: str, sample: Telemetry, now: float) -> str | None:
        """Fold one sample; the vehicle's id when this sample made it ready."""
        view = self.views.get(vehicle)
        if view is None:
            return None
        if isinstance(sample, Status):
            view.status = sample
            if sample.last_text.startswith("PreArm"):
                view.prearm_text = sample.last_text
        elif isinstance(sample, Gps):
            view.gps = sample
        elif isinstance(sample, Home):
            view.home = sample
        if vehicle in self.ready_at or view.reason() is not None:
            return None
        self.ready_at[vehicle] = now
        return vehicle

    def pending(self) -> dict[str, str]:
        """Every vehicle not ready yet, with the reason."""
        out = {}
        for vid, view in self.views.items():
            if vid not in self.ready_at and (why := view.reason()) is not None:
                out[vid] = why
        return out

    def ready(self) -> bool:
        return len(self.ready_at) == len(self.views)
