"""The demo's analysis, without ROS: per-mode transmissibility of recorded runs, the table, the
figures.

Each run is excited by a periodic sweep along the base direction that moves every mode
equally; the modal transmissibility is the DFT ratio over whole periods of a steady window
(core/identify.py, periodic_modal_transmissibility), exact at the period's harmonics, and each
mode's eta, corner frequency and damping ratio are identified from it (identify_modes). The
sweep, the identification and the spread are the core's, as the tests use them.

That DFT is exact only once the start-up ring-down has died out: a run settles for its loop's
decay time tau times ln(1 / 0.002) first (core/frf_plan.py), and the period before the
analysed one bounds what is left (core.identify.periodic_settling_error); above
ESTIMATE_TOLERANCE the demo says so.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from iso_controller.core.design import transmissibility_isotropic
from iso_controller.core.frf_plan import settle_time_s
from iso_controller.core.identify import (identify_modes, isotropy_spread,
                                          periodic_modal_transmissibility,
                                          periodic_settling_error)
from iso_controller.core.settings import ControllerSettings

TABLE_FREQUENCIES_HZ = (1.0, 5.0, 10.0, 50.0)
IDENTIFICATION_BAND_HZ = {'isotropic': (1.0, 20.0), 'decentralized': (1.0, 200.0),
                          'off': (1.0, 200.0)}
#: The relative error of |T| the demo's figures are meant to hold to; a run whose steady
#: state check finds more left of its start-up transient is flagged.
ESTIMATE_TOLERANCE = 0.01
#: Where the table's |T| figures are read (the isolation band the tests hold to 1 %), Hz.
ISOLATION_BAND_HZ = (1.0, 10.0)


@dataclasses.dataclass
class RunRecord:
    """One run's steady window: readings (N, 6) and the settings the controller had."""

    name: str
    settings: ControllerSettings
    sample_rate_hz: float
    period_samples: int
    base_accel: np.ndarray
    payload_accel: np.ndarray
    command: np.ndarray
    wall_time_s: float = float('nan')
    max_frequency_hz: float = 225.0       # the analysis stops where the sweep's energy does
    settle_s: float = float('nan')        # simulated time before the window
    decay_time_s: float = 0.0             # the loop's slowest decay time, s (core.frf_plan)
    base_before: np.ndarray | None = None       # the period before the window, if recorded
    payload_before: np.ndarray | None = None


@dataclasses.dataclass
class RunAnalysis:
    record: RunRecord
    frequencies_hz: np.ndarray
    modal: np.ndarray                     # (F, 6) transmissibility per mode
    eta: np.ndarray
    corner_hz: np.ndarray
    damping_ratio: np.ndarray
    settling_error: np.ndarray | None = None    # (F, 6) bound on the transient left, or None

    def magnitude_at(self, f_hz: float) -> np.ndarray:
        k = int(np.argmin(np.abs(self.frequencies_hz - f_hz)))
        return np.abs(self.modal[k])


def analyse_run(model, record: RunRecord) -> RunAnalysis:
    f, modal = periodic_modal_transmissibility(model, record.base_accel, record.payload_accel,
                                               record.sample_rate_hz, record.period_samples)
    keep = f <= min(0.4 * record.sample_rate_hz, record.max_frequency_hz)
    f, modal = f[keep], modal[keep]
    found = identify_modes(model, f, modal, record.settings,
                           band_hz=IDENTIFICATION_BAND_HZ[record.settings.mode])
    settling = None
    p = record.period_samples
    if record.base_before is not None and record.base_before.shape[0] == p:
        _, settling = periodic_settling_error(
            model, np.vstack([record.base_before, record.base_accel]),
            np.vstack([record.payload_before, record.payload_accel]), record.sample_rate_hz,
            p, record.decay_time_s)
        settling = settling[keep]
    return RunAnalysis(record, f, modal, found.eta, found.corner_hz, found.damping_ratio,
                       settling)


def isolation_band_settling_error(analysis: RunAnalysis) -> np.ndarray | None:
    """Per mode, the largest bound on the transient left at 1-10 Hz (relative), or None."""
    if analysis.settling_error is None:
        return None
    f = analysis.frequencies_hz
    band = (f >= ISOLATION_BAND_HZ[0]) & (f <= ISOLATION_BAND_HZ[1])
    return np.nanmax(analysis.settling_error[band], axis=0)


def warnings(analyses: list[RunAnalysis]) -> list[str]:
    """What the runs cannot support: a settle time shorter than the loop's ring-down needs,
    no period before the window to check the steady state, or a transient left above
    ESTIMATE_TOLERANCE in the isolation band."""
    out = []
    for a in analyses:
        r = a.record
        needed = settle_time_s(r.decay_time_s)
        if r.settle_s < needed - 1.0 / r.sample_rate_hz:     # the run rounds to samples
            out.append(f'{r.name}: settled {r.settle_s:.3g} s, but the loop rings for '
                       f'{r.decay_time_s:.3g} s per e-fold and needs {needed:.3g} s '
                       '(--settle-s) for its start-up transient to fall below 0.2 %')
        error = isolation_band_settling_error(a)
        if error is None:
            out.append(f'{r.name}: no whole period before the window: the steady state is '
                       'not checked (settle for at least one period)')
        elif np.nanmax(error) > ESTIMATE_TOLERANCE:
            worst = int(np.nanargmax(error))
            out.append(f'{r.name}: not in steady state: the start-up transient may still '
                       f'change |T| by up to {100 * error[worst]:.3g} % at 1-10 Hz (mode '
                       f'{worst + 1}); settle longer')
    return out


def design_magnitude(model, settings: ControllerSettings, f_hz) -> np.ndarray:
    """|T| of eq. 27 (the paper's design, no filters) at f_hz."""
    s = 2j * math.pi * np.asarray(f_hz, dtype=float)
    return np.abs(transmissibility_isotropic(s, model.c_over_k, settings.eta,
                                             2 * math.pi * settings.corner_frequency_hz,
                                             settings.damping_ratio))


def table(model, analyses: list[RunAnalysis]) -> str:
    """The per-mode table: identified parameters and |T| at 1/5/10/50 Hz, run by run."""
    lines = []
    head = (f'{"run":<14}{"mode":>5}{"f_n Hz":>9}{"eta":>8}{"f_c Hz":>9}{"zeta":>8}'
            + ''.join(f'{"|T| " + format(f, "g") + " Hz":>12}' for f in TABLE_FREQUENCIES_HZ))
    lines.append(head)
    lines.append('-' * len(head))
    for a in analyses:
        for i in range(6):
            mags = ''.join(f'{a.magnitude_at(f)[i]:>12.4g}' for f in TABLE_FREQUENCIES_HZ)
            lines.append(f'{a.record.name if i == 0 else "":<14}{i + 1:>5}'
                         f'{model.natural_frequencies_hz[i]:>9.2f}{a.eta[i]:>8.3f}'
                         f'{a.corner_hz[i]:>9.3f}{a.damping_ratio[i]:>8.3f}{mags}')
        lines.append(f'{"":<14}{"spread":>14}{100 * isotropy_spread(a.eta):>7.1f}%'
                     f'{100 * isotropy_spread(a.corner_hz):>8.1f}%'
                     f'{100 * isotropy_spread(a.damping_ratio):>7.1f}%')
    design = ControllerSettings()
    lines.append(f'{"eq. 27":<14}{"all":>5}{"":>9}{design.eta:>8.3f}'
                 f'{design.corner_frequency_hz:>9.3f}{design.damping_ratio:>8.3f}'
                 + ''.join(f'{design_magnitude(model, design, f):>12.4g}'
                           for f in TABLE_FREQUENCIES_HZ))
    return '\n'.join(lines)


def summary(model, analyses: list[RunAnalysis]) -> dict:
    out = {'natural_frequencies_hz': model.natural_frequencies_hz.tolist(), 'runs': {}}
    for a in analyses:
        out['runs'][a.record.name] = {
            'settings': a.record.settings.to_dict(),
            'wall_time_s': a.record.wall_time_s,
            'settle_s': a.record.settle_s, 'decay_time_s': a.record.decay_time_s,
            'settling_error_1_10hz': (None if isolation_band_settling_error(a) is None
                                      else isolation_band_settling_error(a).tolist()),
            'eta': a.eta.tolist(), 'corner_hz': a.corner_hz.tolist(),
            'damping_ratio': a.damping_ratio.tolist(),
            'spread': {'eta': isotropy_spread(a.eta),
                       'corner_hz': isotropy_spread(a.corner_hz),
                       'damping_ratio': isotropy_spread(a.damping_ratio)},
            'magnitude': {f'{f:g}': a.magnitude_at(f).tolist() for f in TABLE_FREQUENCIES_HZ},
        }
    return out


def plot(model, analyses: list[RunAnalysis], transmissibility_png, time_png) -> None:
    """Per-mode transmissibility, a panel per run (like the paper's Figs. 3, 5, 10), and the
    payload acceleration over the window (like Fig. 8)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(analyses), figsize=(5 * len(analyses), 4.2), sharey=True,
                             squeeze=False)
    design = ControllerSettings()
    for ax, a in zip(axes[0], analyses):
        for i in range(6):
            ax.loglog(a.frequencies_hz, np.abs(a.modal[:, i]),
                      label=f'mode {i + 1} ({model.natural_frequencies_hz[i]:.0f} Hz)')
        ax.loglog(a.frequencies_hz, design_magnitude(model, design, a.frequencies_hz), 'k--',
                  lw=1, label='eq. 27 (the design)')
        ax.set_title(a.record.name)
        ax.set_xlabel('frequency (Hz)')
        ax.set_xlim(1, a.frequencies_hz[-1])
        ax.grid(True, which='both', alpha=0.3)
    axes[0][0].set_ylabel('modal transmissibility |q / d|')
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(transmissibility_png, dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 3.6))
    for a in analyses:
        r = a.record
        t = np.arange(r.payload_accel.shape[0]) / r.sample_rate_hz
        ax.plot(t, r.payload_accel[:, 2], lw=0.6, label=f'{r.name}: payload z')
    r = analyses[0].record
    ax.plot(np.arange(r.base_accel.shape[0]) / r.sample_rate_hz, r.base_accel[:, 2], 'k', lw=0.4,
            alpha=0.5, label='base z')
    ax.set_xlabel('time in the window (s)')
    ax.set_ylabel('acceleration (m/s$^2$)')
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(time_png, dpi=120)
    plt.close(fig)
