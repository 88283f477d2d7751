"""Squirrel-cage induction motor under an open-loop scalar (V/f) drive: the test bench of
paper [DFIM] section 6 (1 kW motor at 600 rpm, load bank, series stator resistors).

Machine: the standard fifth-order dq model in the synchronous frame of the stator voltage
(amplitude-invariant Park transform), state ``x = (φ_sd, φ_sq, φ_rd, φ_rq, Ω, θ)`` -- four
flux linkages (Wb), the mechanical speed Ω (rad/s) and the shaft angle θ (rad, read by the
encoder)::

    i_s, i_r from φ = L i        (L_s = L_ls + L_m, L_r = L_lr + L_m, mutual L_m)
    dφ_sd/dt = V_s − R_s,tot i_sd + ω_e φ_sq      dφ_sq/dt = − R_s,tot i_sq − ω_e φ_sd
    dφ_rd/dt = − R_r i_rd + (ω_e − N_p Ω) φ_rq    dφ_rq/dt = − R_r i_rq − (ω_e − N_p Ω) φ_rd
    J dΩ/dt = T_em − f_v Ω − T_L,   T_em = (3/2) N_p (φ_sd i_sq − φ_sq i_sd)
    dθ/dt = Ω

with ``ω_e = 2π f`` the inverter frequency and ``R_s,tot = R_s + R_ext`` (the series resistor
per phase of section 6 that varies the stator resistance).

Drive (standard open-loop V/f): the frequency command ``f*`` (600 rpm ↔ 20 Hz for the 4-pole
machine, plus an identification dither) passes a ramp limiter (``f_rate`` Hz/s) and sets the
voltage amplitude ``V_s = K_vf f + V_0`` (``V_0``: low-frequency boost for the R_s drop).  No
speed loop: the measurements never reach the drive, so an injected sensor fault does not
change the machine's trajectory.

Load: a DC generator feeding a resistor bank (section 6): its torque is proportional to speed,
``T_L = T_level · Ω / Ω_600`` with ``T_level`` the torque at 600 rpm, switched in steps.

Measurements at ``T_s`` (2 ms):

* speed: incremental encoder of 1 024 pulses/rev read in quadrature (4 096 counts/rev); the
  speed is the count difference over a window of ``encoder_window`` samples (M method),
  ``Ω_meas = 2π Δn / (4096 · W T_s)``: quantised to 2π/(4096 W T_s) (0.153 rad/s = 1.46 rpm
  with W = 5), lagging by half the window;
* stator current: two Hall sensors on phases a and b with white noise σ_i; the output is the
  current-vector amplitude ``|i_s| = √(i_α² + i_β²)`` (A, amplitude-invariant, the "Is" of
  Figure 15);

then additive sensor faults (:mod:`fdi_monitor.faults`, channels ``speed`` rad/s and ``i_s`` A).

Integration: RK4 with ``h = 100 µs`` (20 steps per sample), inputs held over the sample, in a
numba-compiled loop.  The parameters and their origin: docs/induction_motor.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Mapping

import numpy as np
from numba import njit

from fdi_monitor.faults import FaultScenario, scenario_from_spec
from fdi_monitor.plaindata import check_number_fields

from .excitation import SignalSpec, make_signal

__all__ = ["ImParameters", "ImScenario", "ImSimulator", "ImRun", "CHANNELS", "UNITS", "INPUTS",
           "steady_state", "COUNTS_PER_REV"]

CHANNELS = ("speed", "i_s")
UNITS = ("rad/s", "A")
INPUTS = ("f",)
COUNTS_PER_REV = 4 * 1024     # 1 024 pulses/rev, quadrature decoding
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class ImParameters:
    """Machine, drive, sensor and integration parameters (SI units).

    Machine (a representative 1 kW, 4-pole, 400 V Y / 50 Hz squirrel-cage motor; where each
    value comes from: docs/induction_motor.md):

    R_s : stator resistance per phase, 6.0 Ω.
    R_r : rotor resistance referred to the stator, 5.5 Ω.
    L_ls, L_lr : stator / rotor leakage inductances, 25 mH each (equal split).
    L_m : magnetising inductance, 0.42 H.
    N_p : pole pairs, 2 (1 500 rpm synchronous at 50 Hz, 600 rpm at 20 Hz).
    J : inertia of motor + DC generator, 0.02 kg·m².
    f_v : viscous friction, 0.002 N·m·s/rad.

    Drive:

    K_vf : V/f slope, 6.5 V/Hz (325 V phase amplitude at 50 Hz = 230 V rms).
    V_0 : boost, 20 V.
    f_rate : frequency ramp limit, 20 Hz/s.

    Sensors:

    sample_time : 2 ms.  encoder_window : samples of the speed window W (5 = 10 ms).
    current_noise : Hall-sensor noise σ per phase, 0.03 A.

    step : RK4 step, 100 µs (must divide ``sample_time``).
    """

    R_s: float = 6.0
    R_r: float = 5.5
    L_ls: float = 0.025
    L_lr: float = 0.025
    L_m: float = 0.42
    N_p: int = 2
    J: float = 0.02
    f_v: float = 0.002
    K_vf: float = 6.5
    V_0: float = 20.0
    f_rate: float = 20.0
    sample_time: float = 2e-3
    encoder_window: int = 5
    current_noise: float = 0.03
    step: float = 100e-6

    def __post_init__(self):
        check_number_fields(self, positive=("R_s", "R_r", "L_ls", "L_lr", "L_m", "J", "f_rate", "sample_time", "step"),
                            nonnegative=("f_v", "K_vf", "V_0", "current_noise"),
                            positive_int=("N_p", "encoder_window"), divides=("step", "sample_time"))

    @property
    def substeps(self) -> int:
        return int(round(self.sample_time / self.step))

    @property
    def speed_resolution(self) -> float:
        """Quantum of the measured speed, rad/s."""
        return TWO_PI / (COUNTS_PER_REV * self.encoder_window * self.sample_time)

    def as_array(self) -> np.ndarray:
        Ls, Lr, M = self.L_ls + self.L_m, self.L_lr + self.L_m, self.L_m
        return np.array([self.R_s, self.R_r, Ls, Lr, M, float(self.N_p), self.J, self.f_v,
                         self.K_vf, self.V_0, self.f_rate, self.sample_time, float(self.substeps)])

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@njit(cache=True, inline="always")
def _rhs(x0, x1, x2, x3, x4, we, vs, rs, tlev, p):
    Ls, Lr, M = p[2], p[3], p[4]
    d = Ls * Lr - M * M
    isd = (Lr * x0 - M * x2) / d
    isq = (Lr * x1 - M * x3) / d
    ird = (Ls * x2 - M * x0) / d
    irq = (Ls * x3 - M * x1) / d
    Np = p[5]
    wsl = we - Np * x4
    tem = 1.5 * Np * (x0 * isq - x1 * isd)
    # resistor-bank load: torque proportional to speed, tlev at 600 rpm (62.83 rad/s)
    tl = tlev * x4 / 62.83185307179586
    return (vs - rs * isd + we * x1,
            -rs * isq - we * x0,
            -p[1] * ird + wsl * x3,
            -p[1] * irq - wsl * x2,
            (tem - p[7] * x4 - tl) / p[6],
            x4)


@njit(cache=True)
def _simulate(x, fstate, p, fcmd, tlev, rext, out):
    """Advance ``len(fcmd)`` samples.  ``x`` (6,) state, ``fstate[0]`` ramp-limited frequency;
    ``out[k]`` = (f, V_s, Ω, θ, i_sd, i_sq, T_em, T_L) at t_k, before the step."""
    K = fcmd.shape[0]
    nsub = int(p[12])
    Ts = p[11]
    h = Ts / nsub
    hh = 0.5 * h
    h6 = h / 6.0
    Ls, Lr, M = p[2], p[3], p[4]
    d = Ls * Lr - M * M
    x0, x1, x2, x3, x4, x5 = x[0], x[1], x[2], x[3], x[4], x[5]
    f = fstate[0]
    dmax = p[10] * Ts
    for k in range(K):
        # ramp limiter of the drive: f moves towards the command by at most f_rate·T_s
        df = fcmd[k] - f
        if df > dmax:
            df = dmax
        elif df < -dmax:
            df = -dmax
        f += df
        vs = p[8] * abs(f) + p[9]
        we = 2.0 * math.pi * f
        rs = p[0] + rext[k]
        tk = tlev[k]
        isd = (Lr * x0 - M * x2) / d
        isq = (Lr * x1 - M * x3) / d
        out[k, 0] = f
        out[k, 1] = vs
        out[k, 2] = x4
        out[k, 3] = x5
        out[k, 4] = isd
        out[k, 5] = isq
        out[k, 6] = 1.5 * p[5] * (x0 * isq - x1 * isd)
        out[k, 7] = tk * x4 / 62.83185307179586
        for _ in range(nsub):
            a0, a1, a2, a3, a4, a5 = _rhs(x0, x1, x2, x3, x4, we, vs, rs, tk, p)
            b0, b1, b2, b3, b4, b5 = _rhs(x0 + hh * a0, x1 + hh * a1, x2 + hh * a2, x3 + hh * a3,
                                          x4 + hh * a4, we, vs, rs, tk, p)
            c0, c1, c2, c3, c4, c5 = _rhs(x0 + hh * b0, x1 + hh * b1, x2 + hh * b2, x3 + hh * b3,
                                          x4 + hh * b4, we, vs, rs, tk, p)
            e0, e1, e2, e3, e4, e5 = _rhs(x0 + h * c0, x1 + h * c1, x2 + h * c2, x3 + h * c3,
                                          x4 + h * c4, we, vs, rs, tk, p)
            x0 += h6 * (a0 + 2.0 * b0 + 2.0 * c0 + e0)
            x1 += h6 * (a1 + 2.0 * b1 + 2.0 * c1 + e1)
            x2 += h6 * (a2 + 2.0 * b2 + 2.0 * c2 + e2)
            x3 += h6 * (a3 + 2.0 * b3 + 2.0 * c3 + e3)
            x4 += h6 * (a4 + 2.0 * b4 + 2.0 * c4 + e4)
            x5 += h6 * (a5 + 2.0 * b5 + 2.0 * c5 + e5)
    x[0], x[1], x[2], x[3], x[4], x[5] = x0, x1, x2, x3, x4, x5
    fstate[0] = f


def steady_state(params: ImParameters, frequency: float, load_level: float, r_ext: float = 0.0,
                 ) -> np.ndarray:
    """Steady state ``x`` (6,) (θ = 0) at inverter frequency ``frequency`` (Hz), load level
    ``load_level`` (N·m at 600 rpm) and series resistor ``r_ext`` (Ω).

    With Ω fixed the flux equations are linear, ``0 = V − (R L⁻¹ − W(Ω)) φ``; Ω solves the
    torque balance ``T_em(Ω) = f_v Ω + T_L(Ω)`` on the stable branch (slip below pull-out,
    searched from synchronous speed down).  Raises ``ValueError`` above the pull-out torque.
    """
    from scipy.optimize import brentq

    p = params
    Ls, Lr, M = p.L_ls + p.L_m, p.L_lr + p.L_m, p.L_m
    L = np.array([[Ls, 0, M, 0], [0, Ls, 0, M], [M, 0, Lr, 0], [0, M, 0, Lr]], dtype=float)
    Linv = np.linalg.inv(L)
    R = np.diag([p.R_s + r_ext, p.R_s + r_ext, p.R_r, p.R_r])
    we = TWO_PI * frequency
    V = np.array([p.K_vf * abs(frequency) + p.V_0, 0.0, 0.0, 0.0])

    def flux(om):
        ws = we - p.N_p * om
        W = np.zeros((4, 4))
        W[0, 1], W[1, 0], W[2, 3], W[3, 2] = we, -we, ws, -ws
        return np.linalg.solve(R @ Linv - W, V)

    def balance(om):
        ph = flux(om)
        i = Linv @ ph
        return 1.5 * p.N_p * (ph[0] * i[1] - ph[1] * i[0]) - p.f_v * om - load_level * om / (TWO_PI * 10.0)

    om_sync = we / p.N_p
    grid = np.linspace(om_sync, 0.5 * om_sync, 2001)
    vals = [balance(o) for o in grid]
    for a, b, fa, fb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
        if fa == 0 or fa * fb < 0:
            om = brentq(balance, b, a, xtol=1e-13)
            ph = flux(om)
            return np.array([*ph, om, 0.0])
    raise ValueError(f"steady_state: load level {load_level} N·m exceeds the pull-out torque at "
                     f"{frequency} Hz with R_ext = {r_ext} Ω")


@dataclass(frozen=True)
class ImScenario:
    """Operating conditions of a run (signal specs of :mod:`dfim_fdi.excitation`).

    frequency : inverter frequency command f* in Hz; default APRBS 19–21 Hz (600 rpm ± 30 rpm
        synchronous), holds 0.3–1.5 s: the excitation the identification needs.
    load : load level in N·m at 600 rpm; default APRBS 0–5 N·m with holds 2–8 s (resistor bank
        switched; the rated torque of a 1 kW 4-pole motor is about 6.7 N·m).
    r_ext : series stator resistor per phase in Ω; default APRBS 0–3 Ω with holds 5–20 s.
    """

    frequency: SignalSpec = SignalSpec("aprbs", low=19.0, high=21.0, hold_min=0.3, hold_max=1.5)
    load: SignalSpec = SignalSpec("aprbs", low=0.0, high=5.0, hold_min=2.0, hold_max=8.0)
    r_ext: SignalSpec = SignalSpec("aprbs", low=0.0, high=3.0, hold_min=5.0, hold_max=20.0)

    def to_dict(self) -> dict:
        return {"frequency": self.frequency.to_dict(), "load": self.load.to_dict(),
                "r_ext": self.r_ext.to_dict()}

    @classmethod
    def from_parameter(cls, value: Any) -> "ImScenario":
        """The simulator node's ``scenario`` parameter: ``"bench"`` (the defaults above), or
        YAML text of a mapping with any of ``frequency``, ``load``, ``r_ext`` (each a
        :class:`~dfim_fdi.excitation.SignalSpec` mapping; the others keep their defaults),
        e.g. ``"{load: {kind: constant, value: 2.5}, r_ext: {kind: aprbs, low: 0, high: 1.5}}"``.

        Raises
        ------
        ValueError
            Another name, text that is not YAML, or a mapping with unknown keys or fields.
        """
        import yaml

        if isinstance(value, Mapping):
            return cls.from_dict(value)
        text = str(value).strip()
        if text in ("", "bench"):
            return cls()
        if text.isidentifier():
            raise ValueError(f"parameter `scenario` = {text!r}: the induction motor knows 'bench' or a "
                             "YAML mapping of frequency / load / r_ext signal specs")
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"parameter `scenario`: not valid YAML ({' '.join(str(exc).split())})") from None
        if not isinstance(data, Mapping):
            raise ValueError(f"parameter `scenario` = {text!r}: expected a mapping of frequency / load / "
                             "r_ext signal specs")
        try:
            return cls.from_dict(data)
        except TypeError as exc:    # an unknown SignalSpec field
            raise ValueError(f"parameter `scenario`: {exc}") from None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "ImScenario":
        base = cls()
        unknown = set(d) - {"frequency", "load", "r_ext"}
        if unknown:
            raise ValueError(f"ImScenario: unknown key(s) {sorted(unknown)}; expected frequency, load, r_ext")
        return cls(**{k: (SignalSpec(**v) if isinstance(v, Mapping) else v) for k, v in d.items()}) \
            if d else base


@dataclass
class ImRun:
    """Arrays of a run (K samples at ``sample_time``).

    ``t`` (K,) s; ``u`` (K, 1) applied inverter frequency f (Hz, the model input);
    ``y`` (K, 2) measured [Ω rad/s (encoder), |i_s| A (Hall)] with sensor faults;
    ``y_true`` (K, 2) exact speed and current amplitude; ``faults`` (K, 2) injected sensor
    faults; ``voltage`` (K,) V_s; ``load_torque`` (K,) T_L N·m; ``load_level`` (K,);
    ``r_ext`` (K,) Ω; ``T_em`` (K,) N·m; ``i_s`` (K, 2) (i_sd, i_sq) A.
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_true: np.ndarray
    faults: np.ndarray
    voltage: np.ndarray
    load_torque: np.ndarray
    load_level: np.ndarray
    r_ext: np.ndarray
    T_em: np.ndarray
    i_s: np.ndarray
    meta: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.t)


class ImSimulator:
    """The section 6 test bench: squirrel-cage IM, open-loop V/f drive, load bank, series
    stator resistors, encoder and Hall sensors, additive sensor faults.

    Parameters
    ----------
    params : ImParameters, optional
    scenario : ImScenario or mapping, optional
        Frequency command, load level and series-resistor signals (default
        :class:`ImScenario`).
    faults : FaultScenario or mapping, optional
        Additive sensor faults on ``speed`` (rad/s) and ``i_s`` (A).
    seed : int
        Realisation of the three signals, the encoder's initial angle and the Hall noise.

    Examples
    --------
    >>> run = ImSimulator(seed=1).run(2.0)
    >>> run.y.shape
    (1000, 2)
    >>> sim = ImSimulator(seed=1)          # the same run as a stream (the simulator node's way)
    >>> a, b = sim.advance(300), sim.advance(700)
    >>> bool(np.array_equal(np.vstack([a.y, b.y]), run.y))
    True
    """

    def __init__(self, params: ImParameters | None = None, scenario: ImScenario | Mapping | None = None,
                 faults: FaultScenario | Mapping | None = None, seed: int = 0):
        self.params = ImParameters() if params is None else params
        if not isinstance(self.params, ImParameters):
            raise TypeError(f"`params`: expected ImParameters, got {type(self.params).__name__}")
        if scenario is None:
            scenario = ImScenario()
        elif isinstance(scenario, Mapping):
            scenario = ImScenario.from_dict(scenario)
        self.scenario = scenario
        if faults is None:
            faults = FaultScenario(CHANNELS, {})
        elif isinstance(faults, Mapping):
            faults = scenario_from_spec(faults, CHANNELS)
        if tuple(faults.channels) != CHANNELS:
            raise ValueError(f"`faults`: channels {list(faults.channels)}, expected {list(CHANNELS)}")
        self.faults = faults
        if isinstance(seed, bool) or int(seed) != seed or seed < 0:
            raise ValueError(f"`seed` = {seed!r}: must be a non-negative integer")
        self.seed = int(seed)
        self.reset()

    def describe(self) -> dict:
        return {"simulator": "dfim_fdi.induction_motor.ImSimulator", "seed": self.seed,
                "params": self.params.to_dict(), "scenario": self.scenario.to_dict(),
                "faults": self.faults.to_spec()}

    def reset(self) -> None:
        """Back to t = 0: fresh signal, noise and encoder streams of ``seed``, the machine at
        the steady state of the first inputs."""
        p = self.params
        Ts = p.sample_time
        W = int(p.encoder_window)
        seeds = [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(self.seed).spawn(5)]
        self._signals = [make_signal(self.scenario.frequency, seeds[0], Ts),
                         make_signal(self.scenario.load, seeds[1], Ts),
                         make_signal(self.scenario.r_ext, seeds[2], Ts)]
        self._rng = np.random.default_rng(seeds[3])
        theta0 = float(np.random.default_rng(seeds[4]).uniform(0, TWO_PI))
        self._p = p.as_array()
        # W samples before t = 0 fill the encoder window; the machine starts at steady state
        fcmd, tlev, rext = (s.next_block(W) for s in self._signals)
        self._x = steady_state(p, float(fcmd[0]), float(tlev[0]), float(rext[0]))
        self._x[5] = theta0
        self._fstate = np.array([float(fcmd[0])])
        out = np.empty((W, 8))
        _simulate(self._x, self._fstate, self._p, fcmd, tlev, rext, out)
        self._counts = np.floor(out[:, 3] * (COUNTS_PER_REV / TWO_PI))   # the last W encoder counts
        self._cycles = 0.0     # electrical angle of the dq frame at the next sample, in turns
        self._k = 0            # index of the next sample

    def advance(self, n_samples: int) -> ImRun:
        """The next ``n_samples`` samples (continues the stream; ``run`` = ``reset`` + one
        ``advance``, and any split of a run into blocks gives the same numbers).

        Raises
        ------
        ValueError
            ``n_samples`` is not a positive integer.
        """
        if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 1:
            raise ValueError(f"`n_samples` = {n_samples!r}: must be a positive integer")
        K = int(n_samples)
        p = self.params
        Ts = p.sample_time
        W = int(p.encoder_window)
        fcmd, tlev, rext = (s.next_block(K) for s in self._signals)
        out = np.empty((K, 8))
        _simulate(self._x, self._fstate, self._p, fcmd, tlev, rext, out)
        counts = np.concatenate([self._counts, np.floor(out[:, 3] * (COUNTS_PER_REV / TWO_PI))])
        # the M method: count difference over the last W samples (the encoder's speed lags
        # the true speed by half the window)
        speed = (counts[W:] - counts[:-W]) * (TWO_PI / (COUNTS_PER_REV * W * Ts))
        self._counts = counts[-W:]
        t = (self._k + np.arange(K)) * Ts
        # Hall sensors on phases a, b; i_c = −i_a − i_b (balanced star), αβ from a and b
        # electrical angle of the dq frame (turns, summed sample by sample from t = 0, so that
        # any split into blocks adds in the same order and gives the same bits)
        turns = np.cumsum(np.concatenate([[self._cycles], out[:, 0] * Ts]))
        self._cycles = float(turns[-1])
        turns = turns[:-1]
        ang = TWO_PI * turns
        i_alpha = out[:, 4] * np.cos(ang) - out[:, 5] * np.sin(ang)
        i_beta = out[:, 4] * np.sin(ang) + out[:, 5] * np.cos(ang)
        noise = p.current_noise * self._rng.standard_normal((K, 2))
        i_a = i_alpha + noise[:, 0]
        i_b = (-0.5 * i_alpha + (math.sqrt(3) / 2) * i_beta) + noise[:, 1]
        m_alpha = i_a
        m_beta = (i_a + 2.0 * i_b) / math.sqrt(3)
        i_mag = np.hypot(m_alpha, m_beta)
        y_true = np.column_stack([out[:, 2], np.hypot(out[:, 4], out[:, 5])])
        faults = self.faults.evaluate(t)
        y = np.column_stack([speed, i_mag]) + faults
        self._k += K
        return ImRun(t=t, u=out[:, 0:1].copy(), y=y, y_true=y_true, faults=faults, voltage=out[:, 1].copy(),
                     load_torque=out[:, 7].copy(), load_level=tlev.copy(), r_ext=rext.copy(),
                     T_em=out[:, 6].copy(), i_s=out[:, 4:6].copy(), meta=self.describe())

    def run(self, duration: float) -> ImRun:
        """Simulate ``duration`` seconds (``round(duration/T_s)`` samples) from t = 0, from the
        steady state of the first sample's inputs."""
        duration = float(duration)
        if not (duration > 0 and math.isfinite(duration)):
            raise ValueError(f"`duration` = {duration!r}: must be a positive number of seconds")
        self.reset()
        run = self.advance(max(1, int(round(duration / self.params.sample_time))))
        run.meta["duration"] = duration
        return run
