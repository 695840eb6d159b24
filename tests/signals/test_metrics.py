import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from nrmm.signals import error_metrics, nrmse
from nrmm.signals.metrics import max_abs_error, mean_abs_error, mse


def test_metrics_against_a_hand_computed_case():
    y = [3.0, 3.5, 4.0, 3.0]
    y_hat = [3.1, 3.3, 4.0, 3.0]
    # errors: -0.1, 0.2, 0, 0 -> squared 0.01, 0.04 -> mean 0.0125; range 1.0
    assert mse(y, y_hat) == pytest.approx(0.0125)
    assert nrmse(y, y_hat) == pytest.approx(np.sqrt(0.0125) / 1.0)
    assert max_abs_error(y, y_hat) == pytest.approx(0.2)
    assert mean_abs_error(y, y_hat) == pytest.approx(0.075)
    assert error_metrics(y, y_hat)["nrmse"] == pytest.approx(0.1118033988749895)


def test_nrmse_of_constant_output_is_refused():
    with pytest.raises(ValueError, match="constant measured output"):
        nrmse([1.0, 1.0], [1.0, 2.0])


def test_shape_mismatch_is_refused():
    with pytest.raises(ValueError, match="equal length"):
        mse([1.0, 2.0], [1.0])


@pytest.mark.slow
@settings(max_examples=50, deadline=None)
@given(arrays(float, 20, elements=st.floats(-10, 10)), st.floats(-5, 5))
def test_constant_offset_gives_its_square_and_its_magnitude(y, offset):
    assert mse(y, y + offset) == pytest.approx(offset**2, abs=1e-9)
    assert mean_abs_error(y, y + offset) == pytest.approx(abs(offset), abs=1e-9)
    assert max_abs_error(y, y + offset) == pytest.approx(abs(offset), abs=1e-9)
