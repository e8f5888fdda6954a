"""What each autopilot's own failsafe flies when the station's setpoints stop: its braking
envelope, measured (benchmarks/bench_braking.py; the runs and the fit in
/work/helpers/failsafe-envelopes.md and the README), not assumed.

From the instant its last setpoint was sent (state p0, v0, a_held the last commanded
acceleration), the vehicle flies a_held for `delay` [s] (the autopilot holds the last
attitude + thrust until its offboard-loss timeout fires and its braking mode engages); then
its acceleration turns towards `horizontal` [m/s^2] against its horizontal velocity, and
`vertical` against its vertical velocity, at no more than `jerk`, and is held until at rest;
then it rests. The flown motion stays within `spread` [m] of that model's at
every instant. `gcs.station` hands these to the planner (`planner.safety.braking`), which
keeps every plan's braking from every state clear of the others.

Plain numbers here: `gcs.vehicles` does not import the planner.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FailsafeBraking:
    """A measured braking envelope (see the module docstring).

    Attributes:
        delay: [s] the last commanded acceleration is held this long.
        horizontal: [m/s^2] the horizontal braking deceleration.
        vertical: [m/s^2] the vertical one.
        jerk: [m/s^3].
        spread: [m] the measured scatter about the model, every instant.
        source: How it was measured (runs, on which truth).
    """

    delay: float
    horizontal: float
    vertical: float
    jerk: float
    spread: float
    source: str = ""

    def __str__(self) -> str:
        return (
            f"delay {self.delay:.2f} s, deceleration {self.horizontal:.1f} / "
            f"{self.vertical:.1f} m/s^2 (horizontal / vertical), jerk "
            f"{self.jerk:g} m/s^3, spread {self.spread:.2f} m"
        )


SIMULATOR = FailsafeBraking(
    0.50, 2.5, 2.5, 1.5, 0.06,
    "our simulator (sim.autopilot.braking: PX4's Hold), COM_OF_LOSS_T 0.5 s: 16 runs at "
    "0.5-2 m/s on its physics, braking onset 0.52-0.56 s after the last setpoint, lateral "
    "0.002 m, vertical return to the altitude at the switch up to 1.2 m",
)
"""Our simulator: fitted with a 0.03 m tolerance along the motion (spread 0.06 m)."""
PX4_SITL = FailsafeBraking(
    0.99, 1.5, 1.0, 0.5, 1.8,
    "PX4 SITL (SIH), COM_OF_LOSS_T 0.5 s, COM_OBL_RC_ACT Hold: 32 runs at 0.5-2 m/s on SIH's "
    "truth, onset 0.49-0.99 s, stop 1.1-1.6 m at 0.4-0.9 m/s and 2.2-3.3 m at 1.7-1.9 m/s; "
    "Hold's point and the hold itself wander 0.4-1.8 m aside within 8 s (SIH's EKF: 0.3 m "
    "rms, velocities 0.2-0.9 m/s off)",
)
"""PX4 SITL with SIH: the onset and stop distances bounded with margin, its scatter SIH's
estimator's (a real PX4 needs its own runs)."""
ARDUCOPTER_SITL = FailsafeBraking(
    0.94, 1.5, 1.5, 0.5, 0.15,
    "ArduCopter 4.6.2 SITL, FS_GCS_ENABLE 7 (BRAKE), FS_GCS_TIMEOUT 0.5 s, GUID_TIMEOUT 0.5 s: "
    "16 runs at 0.5-2 m/s on SIM_STATE, onset 0.59-0.75 s, stop about 2.2 s x v, lateral "
    "0.04 m, no overshoot",
)
"""ArduCopter SITL: BRAKE stops gently (a constant-deceleration model needs 1.5 m/s^2). Spread
0.15 m: the 16 runs fitted within 0.10 m, a later run of tests/test_ardupilot_sitl.py came
0.12 m outside the model."""
