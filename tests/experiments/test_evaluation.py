"""The evaluation stage's own measures: the style spread of the held-out shapes."""

import numpy as np
import pytest

from experiments.evaluation import style_spread_metrics


def test_style_spread_is_the_per_entry_std_over_shapes():
    styles = np.array([[0.0, 1.0, 5.0], [2.0, 1.0, 5.0]])  # entry stds 1, 0, 0
    out = style_spread_metrics(styles)
    assert out["style_spread"] == pytest.approx(1.0 / 3)
    assert out["style_norm"] == pytest.approx((np.sqrt(26.0) + np.sqrt(30.0)) / 2)
    assert style_spread_metrics(np.ones((4, 6)))["style_spread"] == 0.0  # a collapsed encoder
    with pytest.raises(ValueError, match="M >= 2"):
        style_spread_metrics(np.ones((1, 6)))
