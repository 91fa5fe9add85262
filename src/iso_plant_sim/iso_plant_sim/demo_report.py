"""The demo's analysis, without ROS: per-mode transmissibility of recorded runs, the table, the
figures.

Each run is excited by a periodic sweep along the base direction that moves every mode
equally; the modal transmissibility is the DFT ratio over whole periods of a steady window
(core/identify.py, periodic_modal_transmissibility), exact at the period's harmonics, and each
mode's eta, corner frequency and damping ratio are identified from it (identify_modes). The
sweep, the identification and the spread are the core's, as the tests use them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from iso_controller.core.design import transmissibility_isotropic
from iso_controller.core.identify import (identify_modes, isotropy_spread,
                                          periodic_modal_transmissibility)
from iso_controller.core.settings import ControllerSettings

TABLE_FREQUENCIES_HZ = (1.0, 5.0, 10.0, 50.0)
IDENTIFICATION_BAND_HZ = {'isotropic': (1.0, 20.0), 'decentralized': (1.0, 200.0),
                          'off': (1.0, 200.0)}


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


@dataclasses.dataclass
class RunAnalysis:
    record: RunRecord
    frequencies_hz: np.ndarray
    modal: np.ndarray                     # (F, 6) transmissibility per mode
    eta: np.ndarray
    corner_hz: np.ndarray
    damping_ratio: np.ndarray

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
    return RunAnalysis(record, f, modal, found.eta, found.corner_hz, found.damping_ratio)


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
