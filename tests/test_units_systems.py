"""Unit systems against independent numbers, PyGran's micro/nano, and columns without units
(issue 18 item 5): to_units converts a column by its declared dimension or names it in a
granxr.errors.UnitsWarning."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

import granxr
from granxr.conventions import COLUMNS, column_info, register_column
from granxr.errors import UnitsWarning
from granxr.units import DIMENSIONS, SYSTEMS, conversion, to_units

CHUTE = "traj/chute_wear/dump.chute"  # real LIGGGHTS 3.8 output with a c_ke column (J)

# 1 SI unit expressed in each system, worked out by hand from the base units:
# micro: 1 kg = 1e9 ug, 1 m = 1e6 um, 1 s = 1e6 us; nano: 1e12 ng, 1e9 nm, 1e9 ns;
# cgs: 1e3 g, 1e2 cm, 1 s; PyGran's micro and nano keep the second.
EXPECTED = {
    # (units, system): number of target units in one SI unit
    ("m s-1", "micro"): 1.0,  # um/us
    ("m s-1", "micro_pygran"): 1e6,  # um/s: PyGran's velocities are 1e6 times granxr's micro
    ("m s-1", "nano"): 1.0,
    ("m s-1", "nano_pygran"): 1e9,
    ("m s-1", "cgs"): 100.0,
    ("N", "micro"): 1e3,  # 1e9 ug * 1e6 um / (1e6 us)^2
    ("N", "micro_pygran"): 1e15,  # 1e9 ug * 1e6 um / s^2: 1e12 times granxr's micro
    ("N", "nano"): 1e3,  # 1e12 ng * 1e9 nm / (1e9 ns)^2
    ("N", "nano_pygran"): 1e21,
    ("N", "cgs"): 1e5,  # dyn
    ("J", "cgs"): 1e7,  # erg
    ("J", "micro"): 1e9,  # 1e9 ug * (1e6 um)^2 / (1e6 us)^2
    ("Pa", "cgs"): 10.0,  # 1 dyn cm-2 = 0.1 Pa
    ("kg m-3", "cgs"): 1e-3,  # g cm-3
    ("kg m-3", "micro_pygran"): 1e-9,  # 1e9 ug / (1e6 um)^3
    ("rad s-1", "micro"): 1e-6,
    ("rad s-1", "micro_pygran"): 1.0,
}


@pytest.mark.parametrize(("units", "system"), sorted(EXPECTED))
def test_factors_against_hand_computed_numbers(units, system):
    factor, _ = conversion(units, system)
    assert math.isclose(factor, EXPECTED[units, system], rel_tol=1e-14)


def test_pygran_systems_are_named_and_keep_seconds():
    assert conversion("m s-1", "micro_pygran")[1] == "um s-1"
    assert conversion("N", "nano_pygran")[1] == "ng nm s-2"
    assert SYSTEMS["micro"]["T"] == ("us", 1e-6) and SYSTEMS["micro_pygran"]["T"] == ("s", 1.0)
    ds = granxr.testing.make_trajectory(4, 2, seed=0)
    # granxr's micro and PyGran's differ by exactly 1e6 in velocity and 1e12 in force
    ratio_v = to_units(ds, "micro_pygran").vx / to_units(ds, "micro").vx
    ratio_f = to_units(ds, "micro_pygran").fx / to_units(ds, "micro").fx
    np.testing.assert_allclose(ratio_v.values, 1e6, rtol=1e-14)
    np.testing.assert_allclose(ratio_f.values, 1e12, rtol=1e-14)
    # time is not scaled in PyGran's systems
    np.testing.assert_allclose(to_units(ds, "nano_pygran").time, ds.time, rtol=0)


def test_column_without_units_is_named_in_a_warning(data_dir):
    ds = granxr.open_trajectory(data_dir / CHUTE)
    assert "units" not in ds.c_ke.attrs
    with pytest.warns(UnitsWarning, match=r"to_units\('micro'\).*c_ke \(no units\)"):
        micro = to_units(ds, "micro")
    np.testing.assert_array_equal(micro.c_ke.values, ds.c_ke.values)  # left as it was
    with pytest.warns(UnitsWarning, match="c_ke"):
        ds.c_ke.gran.to_units("cgs")  # a DataArray too
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        to_units(ds, "si")  # nothing to convert: values are as read (SI), no warning


def test_column_declared_by_dimension_converts(data_dir):
    ds = granxr.open_trajectory(data_dir / CHUTE)
    try:
        col = register_column("c_ke", dimension="energy", long_name="kinetic energy per atom")
        assert col.units == "J" and column_info("c_ke").units == "J"
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            micro = to_units(ds, "micro")  # declared after opening: the table is consulted
            opened = granxr.open_trajectory(data_dir / CHUTE, units="cgs")  # or when reading
    finally:
        COLUMNS.pop("c_ke", None)
    assert micro.c_ke.attrs["units"] == "ug um2 us-2"
    np.testing.assert_allclose(micro.c_ke.values, ds.c_ke.values * 1e9, rtol=1e-14)
    assert opened.c_ke.attrs["units"] == "g cm2 s-2"
    np.testing.assert_allclose(opened.c_ke.values, ds.c_ke.values * 1e7, rtol=1e-14)
    # independent check that LIGGGHTS' c_ke (compute ke/atom) is an energy: 1/2 m v^2 in each
    # system, from the converted mass and velocity
    for out in (ds, micro, opened):
        v2 = out.vx**2 + out.vy**2 + out.vz**2
        # (the dump prints 6 significant digits)
        np.testing.assert_allclose(out.c_ke.values, 0.5 * out.mass * v2, rtol=1e-4)


def test_unreadable_units_are_named():
    ds = granxr.testing.make_trajectory(3, 1, seed=1)
    ds["foo"] = ds.x.copy()
    ds.foo.attrs["units"] = "m s--1"
    with pytest.warns(UnitsWarning, match=r"foo \(units 'm s--1' not understood\)"):
        out = to_units(ds, "cgs")
    assert out.foo.attrs["units"] == "m s--1"
    np.testing.assert_allclose(out.x.values, ds.x.values * 100)  # the rest is converted


def test_register_column_refuses_what_it_cannot_honour():
    with pytest.raises(ValueError, match="unknown dimension 'enrgy'"):
        register_column("c_x", dimension="enrgy")
    with pytest.raises(ValueError, match="units 'N' are not those of dimension 'energy'"):
        register_column("c_x", "N", dimension="energy")
    with pytest.raises(ValueError, match="malformed unit"):
        register_column("c_x", "m s--1")
    assert "c_x" not in COLUMNS
    try:
        assert register_column("c_x", "N m", dimension="energy").units == "N m"  # same dims
    finally:
        COLUMNS.pop("c_x")
    for name, units in DIMENSIONS.items():  # every dimension converts to every system
        for system in SYSTEMS:
            assert conversion(units, system)[0] > 0, (name, system)
