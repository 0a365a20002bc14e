"""References: exact derivatives, by comparison with central differences."""

from __future__ import annotations

import numpy as np
import pytest

from drive.core.reference import REFERENCES, StepRamp, make_reference


@pytest.mark.parametrize("name", ["chirp", "sine", "constant", "step-ramp"])
def test_derivatives_match_finite_differences(name: str) -> None:
    ref = make_reference(name)
    h = 1e-5
    for t in np.linspace(0.3, 140.0, 37):
        if isinstance(ref, StepRamp) and abs(t - ref.ramp_start) < 1e-3:
            continue
        _, rd, rdd = ref(float(t))
        rp, rdp, _ = ref(float(t + h))
        rm, rdm, _ = ref(float(t - h))
        assert rd == pytest.approx((rp - rm) / (2 * h), rel=1e-5, abs=1e-7)
        assert rdd == pytest.approx((rdp - rdm) / (2 * h), rel=1e-5, abs=1e-6)


def test_step_ramp_shape() -> None:
    ref = StepRamp(step=2.0, ramp_start=5.0, slope=0.5)
    assert ref(0.0) == (2.0, 0.0, 0.0)
    assert ref(7.0) == (3.0, 0.5, 0.0)


def test_chirp_is_the_paper_signal() -> None:
    ref = make_reference("chirp")
    t = 12.3
    assert ref(t)[0] == pytest.approx(np.cos(0.01 * t * t))


def test_unknown_reference_names_the_choices() -> None:
    with pytest.raises(ValueError, match=r"unknown reference .square..*chirp"):
        make_reference("square")
    with pytest.raises(ValueError, match="reference 'sine'"):
        make_reference("sine", period=3.0)
    assert set(REFERENCES) == {"chirp", "step-ramp", "constant", "sine"}
