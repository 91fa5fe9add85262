"""Controller settings: the controller node's parameters as one validated value.

The node, the offline re-run of a bag and the demos all build their law from here, so the
same parameter values give the same law everywhere.
"""

from __future__ import annotations

import dataclasses
import math

from .control_law import ControlLaw, DiscreteLaw, FilterSpec
from .controller import DEFAULT_REPLAY_S, DiscreteController
from .design import DesignError, ModalGains, decentralized_gains, isotropic_gains
from .discrete_design import design_discrete
from .mechanism import MechanismModel
from .stability import LoopStability, loop_stability

__all__ = ['DESIGNS', 'MODES', 'ControllerSettings', 'SettingsError', 'UnstableLoop',
           'build_gains', 'nearest_stable_setting',
           'build_law', 'build_controller', 'compensates', 'controller_for', 'replay_seconds',
           'start_controller', 'uses_discrete_design']

#: Operating modes of the controller.
MODES = ('isotropic', 'decentralized', 'off')
#: How the isotropic law is realised sampled (docs/control_law.md): the continuous design
#: discretised with extrapolation of r, or the discrete design for the rate and delay.
DESIGNS = ('continuous', 'discrete')


class SettingsError(ValueError):
    """Settings that cannot make a controller; the message says which value and why."""


class UnstableLoop(SettingsError):
    """A law that can be built but fails the stability gate (stability.py) on its model."""

    def __init__(self, message: str, stability: LoopStability):
        super().__init__(message)
        self.stability = stability


@dataclasses.dataclass(frozen=True)
class ControllerSettings:
    """Everything that defines the sampled law. SI units except where a name says Hz.

    Attributes:
        mode: 'isotropic' (the paper's eq. 20 with eq. 26 gains), 'decentralized' (g_I / s
            in every leg, eq. 13, the paper's baseline) or 'off' (zero force).
        eta: rate of low-frequency transmissibility, in (0, 1).
        corner_frequency_hz: corner frequency f_c of eq. 27, Hz.
        damping_ratio: active damping ratio zeta_a, > 0.
        decentralized_gain_i: g_I of the decentralized baseline, 1/s (Sec. II.B: 300).
        sample_rate_hz: the loop's sample rate, Hz.
        highpass_hz, highpass_order, lowpass_hz, lowpass_order: the band-limiting filter L(s)
            (0 Hz disables a filter).
        delay_compensation: extrapolate the passive force over the hold and the loop delay.
        loop_delay_samples: whole samples between a sensor sample and the moment its command
            is applied, beyond the zero-order hold: 0 in lockstep, 1 when the command is
            applied at the next sample (a free-running rig).
        force_limit_n: symmetric actuator force limit, N; 0 for none.
        design: 'continuous' (eq. 26 discretised, r extrapolated when delay_compensation)
            or 'discrete' (core.discrete_design: each mode's controller designed for the
            sampled plant at sample_rate_hz with loop_delay_samples, its own predictor in
            place of delay_compensation). Only the isotropic mode has a discrete design.
    """

    mode: str = 'isotropic'
    eta: float = 0.5
    corner_frequency_hz: float = 5.0
    damping_ratio: float = 1.0
    decentralized_gain_i: float = 300.0
    sample_rate_hz: float = 10000.0
    highpass_hz: float = 1.0
    highpass_order: int = 2
    lowpass_hz: float = 600.0
    lowpass_order: int = 2
    delay_compensation: bool = True
    loop_delay_samples: int = 0
    force_limit_n: float = 0.0
    design: str = 'continuous'

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, values: dict) -> 'ControllerSettings':
        """Settings from a mapping (a parameter YAML's ros__parameters); unknown keys refused."""
        unknown = sorted(set(values) - set(cls.field_names()))
        if unknown:
            raise SettingsError(f'unknown controller setting(s) {unknown}; known: '
                                f'{list(cls.field_names())}')
        return cls(**values)

    def replace(self, **changes) -> 'ControllerSettings':
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def filters(self) -> FilterSpec:
        try:
            return FilterSpec(highpass_hz=float(self.highpass_hz),
                              highpass_order=int(self.highpass_order),
                              lowpass_hz=float(self.lowpass_hz),
                              lowpass_order=int(self.lowpass_order))
        except ValueError as error:
            raise SettingsError(str(error)) from None

    def check(self) -> None:
        """Range checks that need no model. Raises SettingsError naming the value."""
        if self.mode not in MODES:
            raise SettingsError(f'mode must be one of {list(MODES)}, got {self.mode!r}')
        if self.design not in DESIGNS:
            raise SettingsError(f'design must be one of {list(DESIGNS)}, got {self.design!r}')
        if not (math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            raise SettingsError(f'sample_rate_hz must be positive, got {self.sample_rate_hz}')
        nyquist = self.sample_rate_hz / 2
        for name in ('highpass_hz', 'lowpass_hz'):
            value = getattr(self, name)
            if math.isfinite(value) and value >= nyquist:
                raise SettingsError(f'{name} = {value} Hz is not below the Nyquist frequency '
                                    f'{nyquist:g} Hz of sample_rate_hz = {self.sample_rate_hz:g}')
        if int(self.loop_delay_samples) != self.loop_delay_samples \
                or not 0 <= self.loop_delay_samples <= 100:
            raise SettingsError(f'loop_delay_samples must be a whole number from 0 to 100, '
                                f'got {self.loop_delay_samples}')
        if not (math.isfinite(self.force_limit_n) and self.force_limit_n >= 0):
            raise SettingsError(f'force_limit_n must be >= 0 N (0: no limit), '
                                f'got {self.force_limit_n}')
        if not (math.isfinite(self.decentralized_gain_i) and self.decentralized_gain_i >= 0):
            raise SettingsError(f'decentralized_gain_i must be finite and >= 0, '
                                f'got {self.decentralized_gain_i}')
        self.filters()


def build_gains(model: MechanismModel, settings: ControllerSettings) -> ModalGains:
    """The modal gains the settings ask for on this model (eq. 26, or eq. 13's g_I)."""
    try:
        if settings.mode == 'decentralized':
            return decentralized_gains(settings.decentralized_gain_i)
        return isotropic_gains(model.omega, model.c_over_k, float(settings.eta),
                               2 * math.pi * float(settings.corner_frequency_hz),
                               float(settings.damping_ratio))
    except DesignError as error:
        raise SettingsError(str(error)) from None


def build_law(model: MechanismModel, settings: ControllerSettings,
              base_accel: bool = True) -> DiscreteLaw:
    """Validate the settings against the model and discretise the law they define.

    base_accel: the loop gives the controller the base's six-axis acceleration (a
    SensorFrame, an in-process loop, the simulators): the discrete design may feed it
    forward (DiscreteLaw.uses_base_accel). False for a loop without it (the controller
    node's input legs), whose discrete design then predicts from the leg forces alone.

    The isotropic gains are checked even in the other modes, so that a later switch to
    'isotropic' cannot fail on values accepted earlier.

    Every law but 'off' then passes the stability gate (stability.py): the poles of its
    sampled loop on this model, at the settings' rate and loop delay, decay at
    GATE_DECAY_RATE (0.2/s) or faster.

    Raises:
        SettingsError: with the reason, for any value that cannot make a stable law
            (UnstableLoop for one that builds but fails the gate).
    """
    law = _built_law(model, settings, base_accel)
    if settings.mode != 'off':
        verdict = loop_stability(model, controller_for(law, settings))
        if not verdict.stable:
            raise UnstableLoop(f'{settings.mode} law refused by the stability gate: '
                               f'{verdict.describe()}', verdict)
    return law


def _built_law(model: MechanismModel, settings: ControllerSettings,
               base_accel: bool) -> DiscreteLaw:
    settings.check()
    gains = build_gains(model, settings.replace(mode='isotropic'))
    filters = settings.filters()
    fs = float(settings.sample_rate_hz)
    isotropic = ControlLaw.isotropic(model, gains, filters)
    try:
        # The discrete design is checked in every mode too: a refused one names the
        # lowest corner that passes, and a later switch to 'isotropic' cannot fail.
        discrete = design_discrete(model, isotropic, fs, int(settings.loop_delay_samples),
                                   float(settings.corner_frequency_hz),
                                   float(settings.eta), float(settings.damping_ratio),
                                   base_accel=base_accel) \
            if settings.design == 'discrete' else None
        if settings.mode == 'off':
            return ControlLaw.off().discretize(fs)
        if settings.mode == 'decentralized':
            return ControlLaw.decentralized(build_gains(model, settings),
                                            filters).discretize(fs)
        return discrete.discrete_law() if discrete is not None else isotropic.discretize(fs)
    except (DesignError, ValueError) as error:
        note = '' if base_accel or settings.design != 'discrete' else (
            ' (designed without the base acceleration, which this input does not carry)')
        raise SettingsError(str(error) + note) from None


def nearest_stable_setting(model: MechanismModel, current: ControllerSettings,
                           wanted: ControllerSettings, base_accel: bool = True,
                           steps: int = 12) -> tuple[str, float] | None:
    """For a change of one numeric setting that build_law refuses: (name, value), the value
    closest to the wanted one, between it and the current (passing) one, whose law
    builds and passes the gate (bisection, `steps` builds at most). None when the change is
    not one numeric setting or the current settings do not pass either."""
    changed = [name for name in ControllerSettings.field_names()
               if getattr(current, name) != getattr(wanted, name)]
    if len(changed) != 1:
        return None
    name = changed[0]
    old, new = getattr(current, name), getattr(wanted, name)
    if isinstance(new, bool) or not isinstance(new, (int, float)) \
            or not math.isfinite(float(new)):
        return None
    whole = isinstance(new, int)

    def passes(value) -> bool:
        try:
            build_law(model, current.replace(**{name: value}), base_accel)
        except SettingsError:
            return False
        return True

    good, bad = old, new
    if not passes(good):
        return None
    for _ in range(steps):
        middle = (good + bad) / 2
        if whole:
            middle = int(round(middle))
            if middle in (good, bad):
                break
        if passes(middle):
            good = middle
        else:
            bad = middle
    if not whole and good:
        # Four significant digits, rounded away from the refused value (the passing side).
        step = 10.0 ** (math.floor(math.log10(abs(good))) - 3)
        rounded = float(f'{(math.ceil if new < good else math.floor)(good / step) * step:.4g}')
        if passes(rounded):
            good = rounded
    return name, good


def uses_discrete_design(settings: ControllerSettings) -> bool:
    """True when the law build_law makes is the discrete design (isotropic mode only)."""
    return settings.design == 'discrete' and settings.mode == 'isotropic'


def compensates(settings: ControllerSettings) -> bool:
    """Whether the controller extrapolates r (DiscreteController.delay_compensation): as
    delay_compensation says, except under the discrete design, whose law predicts r itself
    (extrapolating as well would predict twice)."""
    return bool(settings.delay_compensation) and not uses_discrete_design(settings)


def replay_seconds(settings: ControllerSettings) -> float:
    """How much recorded input a law change to these settings replays (prepare_swap's
    replay_s): 10 s under the discrete design (its predictors' model of each mode shows
    what a shorter replay's start leaves, DiscreteController.prepare_swap), the default 1 s
    otherwise."""
    return 10.0 if uses_discrete_design(settings) else DEFAULT_REPLAY_S


def controller_for(law: DiscreteLaw, settings: ControllerSettings) -> DiscreteController:
    """A fresh DiscreteController running `law` (built from these settings)."""
    return DiscreteController(law, loop_delay_samples=int(settings.loop_delay_samples),
                              delay_compensation=compensates(settings),
                              force_limit=float(settings.force_limit_n) or None)


def build_controller(model: MechanismModel, settings: ControllerSettings) -> DiscreteController:
    """A fresh DiscreteController for the settings (see build_law for the errors)."""
    return controller_for(build_law(model, settings), settings)


def start_controller(model: MechanismModel, settings: ControllerSettings) -> DiscreteController:
    """A controller as the controller node starts one: built, then restart()ed, so that its
    first commands rise from zero (the node may join a rig that is already moving). Offline
    runs that must reproduce a node's commands start theirs here too."""
    controller = build_controller(model, settings)
    controller.restart()
    return controller
