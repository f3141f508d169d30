import math

import pytest

from trhbench.spec import units
from trhbench.spec.units import UnitError, to_si


@pytest.mark.parametrize("text, dim, value", [
    ("100 mm", units.LENGTH, 0.1), ("60 kPa", units.PRESSURE, 6e4), ("1.15 g/cm^3", units.DENSITY, 1150.0),
    ("1 mPa*s", units.VISCOSITY, 1e-3), ("20 mN*m", units.MOMENT, 0.02), ("0.02 N m", units.MOMENT, 0.02),
    ("9.81 m/s^2", units.ACCELERATION, 9.81), ("90 deg", units.NONE, math.pi / 2), ("2 bar", units.PRESSURE, 2e5),
    ("1e-3 s", units.TIME, 1e-3), (0.5, units.LENGTH, 0.5), ("5 ms", units.TIME, 5e-3),
])
def test_quantities_convert_to_si(text, dim, value):
    assert to_si(text, dim) == pytest.approx(value, rel=1e-12)


@pytest.mark.parametrize("text, dim", [("60 kg", units.PRESSURE), ("5 furlong", units.LENGTH),
                                       ("fast", units.TIME), (True, units.LENGTH), ("3", units.LENGTH)])
def test_wrong_dimension_or_unit_is_an_error(text, dim):
    with pytest.raises(UnitError):
        to_si(text, dim)
