"""Typed configuration of the rig: robot, knife, sensor, rates and limits.

Every value carries its unit and the reason for its default. Library code takes these dataclasses;
the CLI builds them once with :func:`rig_config` (``--param KEY=VALUE`` sets a field by its dotted
name, e.g. ``robot.force_limit=25``), and they travel typed from there (campaign ids hash them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from cutlab.config import LATER
from cutlab.errors import InputError

if TYPE_CHECKING:  # numpy only where arrays are made: the CLI imports this module to parse
    import numpy as np

#: The longest dead time the arm's command buffer holds, in control periods.
ARM_MAX_DELAY_TICKS = 64

#: The arm between the velocity command and the servos: ``ideal`` passes the command through (the
#: rig before issue 28); ``identified`` adds the response identified from the real YuMi runs
#: (``cutlab arm``, docs/arm.md): a gain, a first-order lag and a dead time per axis.
ARMS = ("ideal", "identified")


@dataclass(frozen=True)
class RobotConfig:
    """The arm seen from its wrist: three velocity-servoed slides and a compliant knife holder."""

    # N. A weak collaborative arm: YuMi's payload is 0.5 kg per arm and its wrist forces in the real
    # runs (../shared/real-cutting) stay under ~15 N; the rig takes 20 N (docs/rig.md).
    force_limit: float = 20.0
    # The arm takes velocity commands and, like industrial arms (YuMi's EGM interface), integrates
    # them into a position reference that a stiff joint servo tracks: no steady-state velocity
    # error under load (the design asks for <= 1 mm/s under 5 N), a lag of F / servo_kp.
    servo_kp: float = 2.0e4  # N/m: 1 mm of lag at the 20 N limit
    # N s/m. Servo damping, about critical for the moving mass: 2 sqrt(kp m) = 590.
    servo_kv: float = 600.0
    # m/s. Command saturation of the servo (YuMi's TCP speed limit for collaborative work).
    max_speed: float = 0.25
    # kg. Moving mass of the wrist stage: the arm's reflected Cartesian inertia at the wrist
    # (a few kg for a light arm). Gravity-compensated, so only inertia matters.
    wrist_mass: float = 4.0
    # kg. Knife with its holder: a kitchen knife is ~0.1 kg, the holder and sensor flange ~0.2 kg.
    knife_mass: float = 0.3
    # N/m. Series compliance of arm and holder on Y and Z. The 100 Hz admittance loop is a discrete
    # integrator whose gain is K_a * k * T; with K_a up to 0.01 m/(s N) (the real runs) and
    # T = 0.01 s, k = 2500 N/m keeps K_a k T = 0.25, well inside stability, and the ~3 mm
    # deflection at 8 N is in line with a light arm's end-point stiffness (a few kN/m).
    holder_stiffness: float = 2500.0
    # N s/m. Damping of that compliance: about critical for the knife mass (2 sqrt(k m) = 55).
    holder_damping: float = 50.0
    # The arm's response to a velocity command, per axis: the realised velocity v of a command u
    # follows tau v' + v = G u(t - dead), identified from the 33 labelled real runs of
    # ../shared/real-cutting (`cutlab arm --dataset real@v1`: output-error least squares on 23
    # runs; R^2 of the realised velocity on the 10 held out, Y 0.84 and Z 0.70, against 0.58 and
    # 0.19 for the ideal arm; docs/arm.md). tau includes the servo's own lag (servo_kv / servo_kp
    # = 30 ms), which the rig subtracts. X has no real data and takes Y's values. The default
    # stays "ideal" until the joint calibration, fitted with the ideal arm, is refitted with this
    # one (issue 28).
    arm: str = field(default="ideal", metadata=LATER)
    arm_gain_y: float = field(default=0.777, metadata=LATER)  # realised / commanded velocity
    arm_gain_z: float = field(default=0.770, metadata=LATER)
    arm_tau_y: float = field(default=0.190, metadata=LATER)  # s, time constant
    arm_tau_z: float = field(default=0.158, metadata=LATER)
    arm_dead_y: float = field(default=0.039, metadata=LATER)  # s, dead time
    arm_dead_z: float = field(default=0.030, metadata=LATER)

    @property
    def responds(self) -> bool:
        """True where the arm has a response of its own (``arm = "identified"``)."""
        return self.arm == "identified"

    def arm_params(self, control_rate: float) -> np.ndarray:
        """The response as the control loop applies it, (3, 4) per axis X, Y, Z: gain ``G``, the
        lag's factor per control period ``exp(-T / (tau - servo lag))``, the dead time in whole
        periods and its fraction of one more (the command is read between two stored ones)."""
        import numpy as np

        T = 1.0 / control_rate
        servo_lag = self.servo_kv / self.servo_kp
        out = np.zeros((3, 4))
        for i, (g, tau, dead) in enumerate(((self.arm_gain_y, self.arm_tau_y, self.arm_dead_y),
                                            (self.arm_gain_y, self.arm_tau_y, self.arm_dead_y),
                                            (self.arm_gain_z, self.arm_tau_z, self.arm_dead_z))):
            lag = tau - servo_lag
            ticks = dead / T
            whole = min(int(np.floor(ticks)), ARM_MAX_DELAY_TICKS - 1)
            out[i] = (g, float(np.exp(-T / lag)) if lag > 0 else 0.0, whole, min(ticks - whole, 1.0))
        return out


@dataclass(frozen=True)
class KnifeConfig:
    """The blade: a thin plate whose straight edge lies along Y."""

    blade_length: float = 0.20  # m, longer than any object plus the sawing range
    blade_height: float = 0.04  # m, from the edge to the spine
    blade_thickness: float = 0.002  # m, only for the visual and the table contact
    # m/s. Velocity scale of the slice/push ratio xi = |v_y| / (|v_z| + v_xi): xi stays finite
    # when the descent stops, and the yield force is no stiffer a function of the knife's
    # vertical velocity than a 1 kHz explicit step resolves (its slope ~ R L / (|v_z| + v_xi);
    # at 0.2 mm/s the knife chattered and results drifted ~4 % per halving of the timestep).
    # 2 mm/s is below the descent rates of the real runs (1-3 mm/s) and sawing speeds of
    # 2-3 cm/s still reach the friction-limited saturation of xi_e.
    xi_velocity: float = 2.0e-3
    # 1/m. LuGre bristle stiffness per unit normal force (Canudas de Wit et al. 1995, scaled to
    # food, not metal): pre-sliding displacement mu_s / sigma0 ~ 0.5-1 mm on soft wet tissue, the
    # scale of the dwell slip distance. Stiffer bristles (2000/m) under the tens of N a fully
    # embedded potato presses made the stick phase a ~90 Hz explicit spring on the knife and the
    # results drifted with the timestep.
    bristle_stiffness: float = 500.0
    # s/m. Bristle damping per unit normal force; damps stick-phase oscillation of the knife mass
    # (integrated implicitly, as holder-joint damping).
    bristle_damping: float = 15.0
    # m/s. Stribeck velocity: below it friction rises from kinetic to static.
    stribeck_velocity: float = 2.0e-3
    # m. Slip distance over which the blade's contact forgets its age (rate-and-state friction's
    # D_c): the dwell stiction builds at rest and fades after ~0.5 mm of sliding, the scale of
    # the tissue's surface asperities and cut cells.
    dwell_slip_distance: float = 5.0e-4


@dataclass(frozen=True)
class SensorConfig:
    """The wrist force/torque sensor as the controller sees it (OptoForce-class)."""

    force_noise: float = 0.05  # N, std of white noise per sample (OptoForce HEX: ~0.05-0.1 N)
    torque_noise: float = 0.002  # N m, std of white noise per sample
    # N/sqrt(s). Random-walk bias drift after tare; ~0.03 N over a 30 s trial.
    force_drift: float = 0.005
    tare_samples: int = 10  # samples averaged in free air at the start of a trial


@dataclass(frozen=True)
class RigConfig:
    """Everything about the rig that is not the object or the controller."""

    physics_rate: float = 1000.0  # Hz
    control_rate: float = 100.0  # Hz; also the logging rate
    time_limit: float = 60.0  # s
    table_height: float = 0.0  # m, world z of the table top
    # m. Clearance of the knife edge above the object at the start (free air for the tare).
    start_clearance: float = 0.005
    # Protective stop: |F_s| above this (N) for stop_duration (s), as a torque supervisor would.
    stop_force: float = 15.0
    stop_duration: float = 0.2
    # End a trial early once its cut has advanced less than stall_progress (m) in stall_window (s)
    # after first contact: its outcome is decided (it would reach the time limit at that depth).
    # 0 s: never (trials run to their outcome or time limit).
    stall_window: float = 0.0
    stall_progress: float = 2.0e-4
    critical_force: float = 10.0  # N, threshold for "force-critical" time in reports
    contact_force: float = 0.3  # N, |F_s| above which the knife counts as in contact
    cut_through_margin: float = 0.5e-3  # m, edge within this of the table counts as cut through
    # N/m^2 per unit edge length. The object's support (clamp, table, the bulk of the object
    # itself) in series with the material's local stiffness under the edge: the edge spring is
    # k_e = E / (1 + E / support_stiffness). A clamped vegetable shifts and bends by ~0.1 mm/N
    # over a 3 cm edge, i.e. a few 1e5 N/m^2; the cap also keeps the contact's natural
    # frequency on the knife mass (~30 Hz) far below the 1 kHz physics rate.
    support_stiffness: float = 3.0e5
    # s. Viscous relaxation time of the tissue under the edge (Kelvin-Voigt: damping = k_e * tau).
    # Plant tissue relaxes over ms to s (its viscoelasticity); 10 ms damps the knife's ~30 Hz
    # contact oscillation, whose sampled peaks would otherwise depend on the timestep.
    contact_relaxation_time: float = 0.01
    # Rig-wide factors between the class files' material values and this rig, fitted jointly
    # with per-class factors over every calibrated class (carrot and potato, the real YuMi runs;
    # docs/calibration.md, docs/calibration/rig-factors.toml), so that the classes without real
    # runs inherit what the data taught. They are properties of the blade and the rig, not of a
    # food: literature toughness comes from wedge and crack-opening tests that overstate what a
    # sharp kitchen blade pays per area (the fit sits at its bound, 1/18 of the literature:
    # 1/3 found by the first, per-class calibration, times 1/6); the cut faces press on the blade
    # harder than the literature-derived face pressures (x3.5) and slide on it with less
    # friction (x0.40). The factors apply to every class alike, so the classes keep their
    # literature ordering.
    toughness_scale: float = 0.0555731
    face_pressure_scale: float = 3.47328
    # Blade-food friction (static, kinetic and dwell coefficients alike) relative to the class
    # files.
    friction_scale: float = 0.396947
    # How a trial draws its object instance: "jitter" (log-normal material jitter of
    # variation.material_rel_std) or "calibrated" (one member of a calibrated class's
    # ensemble, docs/calibration.md; classes without one are jittered).
    instance_draw: str = "jitter"
    grid_cells: int = 64  # cells of the crack-depth grid along the object's width (~1 mm)
    depth_cells: int = 128  # cells of the material tables along Z (~0.3 mm)
    robot: RobotConfig = field(default_factory=RobotConfig)
    knife: KnifeConfig = field(default_factory=KnifeConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    cutting: bool = True  # False switches the cutting-resistance model off (a control)

    @property
    def physics_dt(self) -> float:
        return 1.0 / self.physics_rate

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        n = round(self.physics_rate / self.control_rate)
        if n < 1 or abs(n * self.control_rate - self.physics_rate) > 1e-6 * self.physics_rate:
            raise InputError(
                f"physics_rate ({self.physics_rate:g} Hz) must be a whole multiple of "
                f"control_rate ({self.control_rate:g} Hz)")
        return n


#: The range of every numeric rig field (dotted name -> (low, high), both inclusive; a low of 0
#: excludes 0 where the name is in _POSITIVE): physical plausibility with margin, and sizes that
#: keep a trial's memory and time bounded (a 1e12 s time limit would allocate its logs up front).
RIG_RANGES: dict[str, tuple[float, float]] = {
    "physics_rate": (100.0, 20_000.0), "control_rate": (1.0, 1000.0), "time_limit": (0.0, 3600.0),
    "table_height": (-1.0, 1.0), "start_clearance": (0.0, 0.1), "stop_force": (0.0, 1000.0),
    "stop_duration": (0.0, 60.0), "stall_window": (0.0, 3600.0), "stall_progress": (0.0, 0.1),
    "critical_force": (0.0, 1000.0), "contact_force": (0.0, 100.0), "cut_through_margin": (0.0, 0.05),
    "support_stiffness": (0.0, 1e9), "contact_relaxation_time": (0.0, 10.0),
    "toughness_scale": (0.0, 1000.0), "face_pressure_scale": (0.0, 1000.0), "friction_scale": (0.0, 1000.0),
    "grid_cells": (4, 4096), "depth_cells": (4, 8192),
    "robot.force_limit": (0.0, 1000.0), "robot.servo_kp": (0.0, 1e9), "robot.servo_kv": (0.0, 1e7),
    "robot.max_speed": (0.0, 10.0), "robot.wrist_mass": (0.0, 1000.0), "robot.knife_mass": (0.0, 100.0),
    "robot.holder_stiffness": (0.0, 1e8), "robot.holder_damping": (0.0, 1e6),
    "robot.arm_gain_y": (0.0, 10.0), "robot.arm_gain_z": (0.0, 10.0), "robot.arm_tau_y": (0.0, 5.0),
    "robot.arm_tau_z": (0.0, 5.0), "robot.arm_dead_y": (0.0, 0.5), "robot.arm_dead_z": (0.0, 0.5),
    "knife.blade_length": (0.0, 2.0), "knife.blade_height": (0.0, 0.5), "knife.blade_thickness": (0.0, 0.05),
    "knife.xi_velocity": (0.0, 1.0), "knife.bristle_stiffness": (0.0, 1e6),
    "knife.bristle_damping": (0.0, 1e6),
    "knife.stribeck_velocity": (0.0, 1.0), "knife.dwell_slip_distance": (0.0, 1.0),
    "sensor.force_noise": (0.0, 100.0), "sensor.torque_noise": (0.0, 10.0), "sensor.force_drift": (0.0, 10.0),
    "sensor.tare_samples": (1, 10_000),
}
#: Fields whose low bound itself is excluded (a rate, a limit, a mass, a stiffness of 0 is no rig).
_POSITIVE = {"time_limit", "stop_force", "stop_duration", "critical_force", "contact_force",
             "support_stiffness", "toughness_scale", "face_pressure_scale", "friction_scale",
             "robot.force_limit", "robot.servo_kp", "robot.max_speed", "robot.wrist_mass", "robot.knife_mass",
             "robot.holder_stiffness", "knife.blade_length", "knife.blade_height", "knife.blade_thickness",
             "knife.xi_velocity", "knife.bristle_stiffness", "knife.stribeck_velocity",
             "knife.dwell_slip_distance"}


def numeric_fields(cfg: Any, prefix: str = "") -> dict[str, float]:
    """Every numeric field of a rig config (nested groups dotted), with its value."""
    import dataclasses

    out: dict[str, float] = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        if dataclasses.is_dataclass(value):
            out.update(numeric_fields(value, f"{prefix}{f.name}."))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            out[f"{prefix}{f.name}"] = value
    return out


def check_ranges(cfg: RigConfig) -> RigConfig:
    """Raise a ConfigError naming ``rig.<field>`` for a value that is not finite or outside
    :data:`RIG_RANGES`."""
    import math

    from cutlab.config import ConfigError

    for key, value in numeric_fields(cfg).items():
        lo, hi = RIG_RANGES[key]
        low_ok = value > lo if key in _POSITIVE else value >= lo
        if not (math.isfinite(value) and low_ok and value <= hi):
            bound = f"({lo:g}, {hi:g}]" if key in _POSITIVE else f"[{lo:g}, {hi:g}]"
            raise ConfigError(f"rig.{key}", f" = {value!r}: must lie in {bound}")
    return cfg


def rig_config(overrides: dict[str, Any] | None = None) -> RigConfig:
    """The default rig with dotted-key overrides (``{"robot.force_limit": 25}``), typed and checked:
    a bad key or value is a :class:`cutlab.config.ConfigError` naming ``rig.<key>``."""
    from cutlab.config import ConfigError, with_overrides
    from cutlab.rig.objects import INSTANCE_DRAWS

    cfg = check_ranges(with_overrides(RigConfig(), overrides or {}, "rig"))
    _ = cfg.substeps  # the rates must fit before any trial runs
    if cfg.robot.arm not in ARMS:
        raise ConfigError("rig.robot.arm", f" = {cfg.robot.arm!r}: expected one of {', '.join(ARMS)}")
    for axis in ("y", "z"):
        dead = getattr(cfg.robot, f"arm_dead_{axis}")
        if dead * cfg.control_rate >= ARM_MAX_DELAY_TICKS:
            raise ConfigError(f"rig.robot.arm_dead_{axis}", f" = {dead!r}: a dead time of "
                              f"{ARM_MAX_DELAY_TICKS} control periods or more is not held")
    if cfg.instance_draw not in INSTANCE_DRAWS:
        raise ConfigError("rig.instance_draw",
                          f" = {cfg.instance_draw!r}: expected one of {', '.join(INSTANCE_DRAWS)}")
    return cfg
