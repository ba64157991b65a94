"""Layouts of the plant blocks the compiled kernel reads (:mod:`ptpin._fast.schema`).

- ``plant``: one :class:`ptpin.plant.Plant` stepped by semi-implicit Euler as
  :class:`ptpin.simulator.Simulator` steps it (effort saturation, URDF
  damping and smoothed Coulomb friction, armature, the hard stops of
  :mod:`ptpin.joint_stops`, divergence speed, physics step).
- ``run``: the loop around it (steps, control period, scores).
- ``item``: what differs per item of a batch besides controller and state.
- ``measure``: one stage of the measurement model between plant and controller
  (:mod:`ptpin.measurement`: noise or delay), outermost wrapper first.
- ``scores``: the running scores of an item (written by the kernel).
"""

from __future__ import annotations

from .schema import Codes, Layout

__all__ = ["CODES", "ITEM", "LAYOUTS", "MEASURE", "MEASURE_KINDS", "PLANT", "RUN", "SCORES"]

PLANT = Layout.of(
    "plant",
    scalars=(
        "dt",
        "saturate",
        "friction_smoothing",
        "max_velocity",
        "world_aba",  # 1: Pinocchio's WORLD-convention ABA (abaInParallel's), 0: LOCAL (pin.aba's)
    ),
    per_joint=(
        "effort_limit",  # [N·m] (+inf: none)
        "damping",  # URDF damping [N·m·s/rad]
        "coulomb",  # URDF friction [N·m]
        "armature",  # [kg·m²]
        "stop",  # 1 where the joint has a hard stop
        "stop_lower",  # [rad]
        "stop_upper",  # [rad]
        "stop_stiffness",  # k [N·m/rad]
        "stop_damping",  # c [N·m·s/rad]
        "q_index",  # configuration index of the joint
        "continuous",  # 1 for a continuous joint (cos, sin)
    ),
)

RUN = Layout.of(
    "run",
    scalars=(
        "n_steps",  # physics steps
        "ratio",  # physics steps per control step (zero-order hold)
        "log_every",  # log one control instant in this many (single runs)
        "T_after",  # [s] start of the "after T" scores
        "dist_table",  # 1: a sampled time-only disturbance table (n_steps, n) is given
        "ref_stride",  # 1: one reference table per item, 0: one shared
        "ref_sinusoid",  # 1: no table, each item's sinusoid reference (ITEM ref_*)
        "e_internal",  # index of the controller's internal "e1" (-1: none, use q - q_ref)
        "eta_internal",  # index of its internal "eta" (-1: none, no bound_violations)
        "has_final_bound",  # 1: score time_to_enter_final_bound against ITEM.final_bound
        "measurements",  # number of MEASURE blocks (0: the controller sees the true state)
    ),
    per_joint=("position_lower", "position_upper", "velocity_limit"),
)

#: What differs between the items of a batch besides the controller and the state:
#: the final bound eta_T of the scores, a sinusoidal disturbance A sin(w t + phi) + c
#: [N·m] (added to any shared sampled table), and with RUN.ref_sinusoid the item's
#: sinusoid reference (:class:`ptpin.Sinusoid`'s resolved coefficients: q = offset +
#: A sin(w t + phi), v = (A w) cos(.), a = (-A w^2) sin(.)), where B sampled tables
#: would take B times the memory and their sampling a tenth of the run.
ITEM = Layout.of(
    "item",
    per_joint=(
        "final_bound", "amplitude", "omega", "phase", "offset",
        "ref_offset", "ref_amplitude", "ref_omega", "ref_phase", "ref_v_amp", "ref_a_amp",
    ),
)  # fmt: skip

#: The measurement stages the kernel runs, by the code in MEASURE.kind.
MEASURE_KINDS: tuple[str, ...] = ("noise", "delay")
#: The plant's integer codes, as the C++ sources name them (the generated header's enums).
CODES: tuple[Codes, ...] = (Codes.of("MeasureKind", "MEASURE_", MEASURE_KINDS),)

#: One stage of the measurement model (:class:`ptpin.measurement.Noisy` or
#: :class:`ptpin.measurement.Delayed`), applied at the reset and every control step,
#: outermost wrapper first. A noise stage adds row ``call`` of its pre-drawn table
#: (:meth:`ptpin.measurement.Noisy.offsets`): q <- integrate(q, dq), v <- v + dv.
MEASURE = Layout.of(
    "measure",
    scalars=(
        "kind",  # index into MEASURE_KINDS
        "steps",  # delay: control steps (the first state until that many have passed)
        "noise_index",  # noise: which (calls, 2, nv) table of the noise array (-1: none)
    ),
)

#: One batch item's running scores (:class:`ptpin.scores.Scorer`), written by the kernel.
SCORES = Layout.of(
    "scores",
    scalars=(
        "n_after", "bound", "position", "velocity", "contacts", "sat_any", "diverged_at",
    ),
    per_joint=("max_e", "sum_e2", "out_final", "out_mrad", "max_tau", "tv", "sat"),
)  # fmt: skip

#: Every plant layout; the kernel's generated header has a view for each.
LAYOUTS: tuple[Layout, ...] = (PLANT, RUN, ITEM, MEASURE, SCORES)
