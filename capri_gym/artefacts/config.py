"""Python side of the artefact stages: frozen dataclasses, packing, seeded streams.

Each stage of capri-artefacts.md section 2 is a small frozen dataclass with an ``enabled``
flag and its physical parameters (defaults = the document's defaults). ``ArtefactConfig``
bundles them with the current limit, the computation delay, motor friction and parameter
mismatch, and packs itself into the flat array read by :mod:`capri_gym.artefacts.stages`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from capri_gym.artefacts import stages as st
from capri_gym.model.dynamics import Friction, plant_array
from capri_gym.model.params import PlantParams

__all__ = [
    "Encoders", "Potentiometer", "VelocityEstimator", "Tachometers", "DAC", "Mismatch",
    "ArtefactConfig", "streams", "noise_blocks", "STREAM_POT", "STREAM_TACH", "STREAM_MISMATCH",
    "NXI",
]

STREAM_POT, STREAM_TACH, STREAM_MISMATCH = 0, 1, 2

AUTO_SUBSTEPS = 2
"""RK4 steps per 1 ms period without friction: within 6e-7 rad of 10 substeps (measured)."""
AUTO_SUBSTEPS_FRICTION = 6
"""With motor friction (tanh of v / 0.01 rad/s): within 2.3e-7 rad of 10 substeps on trajectory 1
(measured for all six stabilisable controllers; 2 substeps give 4.6e-6)."""


def auto_substeps(artefacts: ArtefactConfig, Ts: float = 1e-3) -> int:
    """The default number of RK4 substeps per control period for these artefacts.

    The smallest count from 2 (6 with friction) up to 20 whose substep divides the
    computation delay; a delay on a finer grid needs ``SimConfig.substeps`` set explicitly.
    """
    start = AUTO_SUBSTEPS_FRICTION if artefacts.friction is not None else AUTO_SUBSTEPS
    for n in range(start, 21):
        try:
            artefacts.delay_substeps(Ts, n)
        except ValueError:
            continue
        return n
    raise ValueError(
        f"delay_s={artefacts.delay_s!r} must be a multiple of the substep Ts/n for some n in "
        f"{start}..20 (or set SimConfig.substeps explicitly)"
    )
NXI = st.NXI


def _positive(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be finite and > 0, got {v!r}")


def _nonneg(obj: object, *names: str) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{type(obj).__name__}.{name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True)
class Encoders:
    """Motor encoders on p11 and p22 (2.2): ``lines`` per motor revolution, x``multiplication``."""

    enabled: bool = False
    lines: float = 500.0
    multiplication: float = 4.0

    def __post_init__(self) -> None:
        _positive(self, "lines", "multiplication")

    def step(self, N: float) -> float:
        """Link-side count (rad)."""
        return 2.0 * math.pi / (self.multiplication * self.lines * N)


@dataclass(frozen=True)
class Potentiometer:
    """Elbow potentiometer read by a signed ADC (2.3); noise ``sigma`` in rad RMS."""

    enabled: bool = False
    travel_deg: float = 340.0
    adc_range_v: float = 10.0
    bits: int = 16
    sigma: float = 1.5e-3
    mounting: str = "relative"

    def __post_init__(self) -> None:
        _positive(self, "travel_deg", "adc_range_v", "bits")
        _nonneg(self, "sigma")
        if self.mounting not in ("relative", "absolute"):
            raise ValueError(f"Potentiometer.mounting {self.mounting!r}; allowed: relative, absolute")

    @property
    def gain(self) -> float:
        """V/rad: the full ADC span across the electrical travel."""
        return 2.0 * self.adc_range_v / math.radians(self.travel_deg)


@dataclass(frozen=True)
class VelocityEstimator:
    """Backward difference of the measured p12 and a first-order low-pass (2.4).

    ``cutoff_hz`` = ``math.inf`` gives the raw difference.
    """

    enabled: bool = False
    cutoff_hz: float = 50.0

    def __post_init__(self) -> None:
        if not (isinstance(self.cutoff_hz, (int, float)) and self.cutoff_hz > 0):
            raise ValueError(f"VelocityEstimator.cutoff_hz must be > 0 (inf = raw), got {self.cutoff_hz!r}")

    def alpha(self, Ts: float) -> float:
        """Filter coefficient 1 - exp(-2 pi f_c Ts)."""
        return 1.0 if math.isinf(self.cutoff_hz) else 1.0 - math.exp(-2 * math.pi * self.cutoff_hz * Ts)


@dataclass(frozen=True)
class Tachometers:
    """DC tachometers on both motor shafts (2.5), read by a 16-bit ADC."""

    enabled: bool = False
    gain_v_per_krpm: float = 6.0
    range_v: float = 10.0
    bits: int = 16
    ripple: float = 0.005
    noise_v: float = 5e-3
    clip: bool = True
    burst_v: float = 1.0
    burst_tau_s: float = 2e-3
    burst_len: int = 10
    burst_min: int = 2

    def __post_init__(self) -> None:
        _positive(self, "gain_v_per_krpm", "range_v", "bits", "burst_tau_s")
        _nonneg(self, "ripple", "noise_v", "burst_v", "burst_len", "burst_min")

    def gain(self, N: float) -> float:
        """V per link-side rad/s."""
        return self.gain_v_per_krpm / 1000.0 / (2.0 * math.pi / 60.0) * N

    def clipping_speed(self, N: float) -> float:
        """Link-side speed (rad/s) at which the reading clips."""
        return self.range_v / self.gain(N)


@dataclass(frozen=True)
class DAC:
    """12-bit DAC of the current commands (2.6), full scale +-``full_scale_a``."""

    enabled: bool = False
    bits: int = 12
    full_scale_a: float = 2.4

    def __post_init__(self) -> None:
        _positive(self, "bits", "full_scale_a")


@dataclass(frozen=True)
class Mismatch:
    """Plant versus belief (2.9): J22, k, m2, I2 each times (1 + spread u), u ~ U[-1, 1).

    ``factors`` (4 values, same order) replaces the random draw when given.
    """

    spread: float = 0.1
    factors: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        _nonneg(self, "spread")
        if self.factors is not None and (
            len(self.factors) != 4 or not all(math.isfinite(f) and f > 0 for f in self.factors)
        ):
            raise ValueError(f"Mismatch.factors must be 4 positive values, got {self.factors!r}")

    def apply(self, params: PlantParams, seed: int) -> PlantParams:
        """The true plant of a run with this seed (stream ``mismatch``, drawn at reset)."""
        if self.factors is not None:
            f = np.asarray(self.factors, dtype=float)
        else:
            u = streams(seed)[STREAM_MISMATCH].uniform(-1.0, 1.0, size=4)
            f = 1.0 + self.spread * u
        return params.replace(J22=params.J22 * f[0], k=params.k * f[1], m2=params.m2 * f[2],
                              I2=params.I2 * f[3])


@dataclass(frozen=True)
class ArtefactConfig:
    """All artefact stages of one run; the default is case (a): exact state, current limit.

    Attributes
    ----------
    saturation
        Link-side torque limits (N m) per joint, ``None`` for no limit (7.5 N m = 2.4 A).
    current_unit_a
        Current of the command u = 1 (A), the Gymnasium action scale.
    delay_s
        Computation delay (s), a multiple of the integration substep, 0 <= delay <= Ts.
    friction, mismatch
        Plant-side artefacts, ``None`` when off.
    """

    name: str = "ideal"
    encoders: Encoders = field(default_factory=Encoders)
    potentiometer: Potentiometer = field(default_factory=Potentiometer)
    velocity: VelocityEstimator = field(default_factory=VelocityEstimator)
    tachometers: Tachometers = field(default_factory=Tachometers)
    dac: DAC = field(default_factory=DAC)
    saturation: tuple[float, float] | None = (7.5, 7.5)
    current_unit_a: float = 2.4
    delay_s: float = 0.0
    friction: Friction | None = None
    mismatch: Mismatch | None = None

    def __post_init__(self) -> None:
        if self.saturation is not None:
            s = tuple(self.saturation)
            if len(s) != 2 or not all(isinstance(v, (int, float)) and v > 0 for v in s):
                raise ValueError(
                    f"saturation must be None or two positive torques (N m), got {self.saturation!r}"
                )
        _positive(self, "current_unit_a")
        _nonneg(self, "delay_s")

    @property
    def random_stages(self) -> tuple[bool, bool]:
        """Whether the pot and tach streams are drawn."""
        return self.potentiometer.enabled, self.tachometers.enabled

    def delay_substeps(self, Ts: float, substeps: int) -> int:
        """The delay as a whole number of integration substeps (validated)."""
        n = self.delay_s / (Ts / substeps)
        if self.delay_s > Ts * (1 + 1e-12) or abs(n - round(n)) > 1e-9:
            raise ValueError(
                f"delay_s={self.delay_s!r} must be a multiple of the substep {Ts / substeps!r} s "
                f"between 0 and Ts={Ts!r}"
            )
        return int(round(n))

    def current_limits(self, params: PlantParams) -> tuple[float, float]:
        """Software current limits (A) per joint: the saturation torques / (N Kt); inf if none."""
        if self.saturation is None:
            return (math.inf, math.inf)
        return (self.saturation[0] / params.torque_per_amp, self.saturation[1] / params.torque_per_amp)

    def to_array(self, params: PlantParams, Ts: float = 1e-3, substeps: int | None = None) -> np.ndarray:
        """Pack into the float64 array of :mod:`capri_gym.artefacts.stages` (length ``NA``).

        ``substeps`` (RK4 steps per period; default :func:`auto_substeps`) sets the delay's
        count of substeps.
        """
        substeps = auto_substeps(self, Ts) if substeps is None else substeps
        A = np.zeros(st.NA)
        N, nkt = params.N, params.torque_per_amp
        A[st.A_NKT], A[st.A_IUNIT] = nkt, self.current_unit_a
        lim = (math.inf, math.inf) if self.saturation is None else self.saturation
        A[st.A_IMAX1], A[st.A_IMAX2] = lim[0] / nkt, lim[1] / nkt
        d = self.dac
        A[st.A_DAC_ON], A[st.A_DAC_STEP] = d.enabled, 2 * d.full_scale_a / 2**d.bits
        A[st.A_DAC_LEVELS] = 2 ** (d.bits - 1)
        A[st.A_ENC_ON], A[st.A_ENC_STEP] = self.encoders.enabled, self.encoders.step(N)
        p = self.potentiometer
        A[st.A_POT_ON], A[st.A_POT_G], A[st.A_POT_SIGMA] = p.enabled, p.gain, p.sigma
        A[st.A_POT_STEP], A[st.A_POT_LEVELS] = 2 * p.adc_range_v / 2**p.bits, 2 ** (p.bits - 1)
        A[st.A_POT_ABS] = p.mounting == "absolute"
        A[st.A_VEL_ON], A[st.A_VEL_ALPHA] = self.velocity.enabled, self.velocity.alpha(Ts)
        t = self.tachometers
        A[st.A_TACH_ON], A[st.A_TACH_G], A[st.A_TACH_U] = t.enabled, t.gain(N), t.range_v
        A[st.A_TACH_R], A[st.A_TACH_SA], A[st.A_TACH_CLIP] = t.ripple, t.noise_v, t.clip
        A[st.A_BURST_A], A[st.A_BURST_TAU] = t.burst_v, t.burst_tau_s
        A[st.A_BURST_NLEN], A[st.A_BURST_NMIN] = t.burst_len, t.burst_min
        A[st.A_TACH_STEP], A[st.A_TACH_LEVELS] = 2 * t.range_v / 2**t.bits, 2 ** (t.bits - 1)
        A[st.A_DELAY] = self.delay_substeps(Ts, substeps)
        return A

    def true_plant(self, params: PlantParams, seed: int) -> PlantParams:
        """The plant a run with this seed actually has (mismatch applied when on)."""
        return params if self.mismatch is None else self.mismatch.apply(params, seed)

    def true_plant_array(self, params: PlantParams, seed: int) -> np.ndarray:
        """The compiled plant array of a run: mismatch of this seed and motor friction applied.

        Parameters
        ----------
        params
            The nominal plant (the controllers' belief).
        seed
            Run seed (its ``mismatch`` stream is drawn when mismatch is on).

        Returns
        -------
        numpy.ndarray
            (NP,) array for :mod:`capri_gym.sim.core`.
        """
        return plant_array(self.true_plant(params, seed), self.friction)

    def to_dict(self) -> dict:
        """Every field as plain data (for provenance records)."""
        return dataclasses.asdict(self)


def streams(seed: int) -> list[np.random.Generator]:
    """The three random streams of a run (section 4): [pot, tach, mismatch]."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return [
        np.random.Generator(np.random.PCG64(np.random.SeedSequence(entropy=int(seed), spawn_key=(i,))))
        for i in range(3)
    ]


def noise_blocks(
    random_stages: tuple[bool, bool],
    pot: np.random.Generator,
    tach: np.random.Generator,
    n: int,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """The next ``n`` periods' noise blocks of a run, drawn as section 4 prescribes.

    One call for n periods gives the same numbers as n per-period draws (it runs the core's
    own :func:`capri_gym.artefacts.stages.draw_noise`): column 0 is the pot block, columns 1-6
    the tach block [p11' channel, p22' channel] x [ripple, additive, burst]. A disabled
    stage leaves its columns at 0 and does not touch its stream.

    Parameters
    ----------
    random_stages
        (pot on, tach on), :attr:`ArtefactConfig.random_stages`.
    pot, tach
        The run's streams (:func:`streams` entries 0 and 1).
    n
        Number of periods.
    out
        Optional (n, 7) float64 C-contiguous array to fill.

    Returns
    -------
    numpy.ndarray
        (n, 7) standard normals.
    """
    out = np.empty((n, NXI)) if out is None else out
    st.draw_noise(bool(random_stages[0]), bool(random_stages[1]), pot, tach, out, 0, int(n))
    return out
