"""The bridge's output limiter and command check (pure module, safety.py)."""
import math

import numpy as np
import pytest

from iso_daq_bridge.safety import CommandRefused, OutputLimiter, check_command


def test_limiter_clips_to_each_channel_range_and_counts():
    lim = OutputLimiter([-10.0, -5.0], [10.0, 2.0], sample_rate_hz=1000.0)
    np.testing.assert_array_equal(lim.apply([12.0, 3.0]), [10.0, 2.0])
    np.testing.assert_array_equal(lim.apply([-12.0, -6.0]), [-10.0, -5.0])
    np.testing.assert_array_equal(lim.apply([1.0, 1.0]), [1.0, 1.0])
    assert lim.clipped == 2 and lim.slew_limited == 0


def test_slew_limit_per_sample_then_zero_at_once():
    lim = OutputLimiter([-10.0] * 2, [10.0] * 2, sample_rate_hz=1000.0, slew_v_per_s=100.0)
    out = [lim.apply([1.0, -0.05]) for _ in range(3)]          # at most 0.1 V per sample
    np.testing.assert_allclose(out, [[0.1, -0.05], [0.2, -0.05], [0.3, -0.05]])
    assert lim.slew_limited == 3 and lim.clipped == 0
    np.testing.assert_array_equal(lim.zero(), [0.0, 0.0])     # a fault does not wait
    np.testing.assert_allclose(lim.apply([0.05, 0.05]), [0.05, 0.05])   # within the step
    assert lim.slew_limited == 3
    np.testing.assert_allclose(lim.apply([20.0, 0.05]), [0.15, 0.05])   # clipped, then slewed
    assert lim.clipped == 1 and lim.slew_limited == 4


def test_check_command_refuses_wrong_size_and_non_finite():
    np.testing.assert_array_equal(check_command([1, 2, 3, 4, 5, 6]), [1, 2, 3, 4, 5, 6])
    with pytest.raises(CommandRefused, match='5 forces'):
        check_command([0.0] * 5)
    with pytest.raises(CommandRefused, match=r'legs \[2, 6\]'):
        check_command([0.0, math.nan, 0.0, 0.0, 0.0, math.inf])
