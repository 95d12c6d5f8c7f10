"""The binding's structs against the C compiler's, field by field and by name."""

from __future__ import annotations

import ctypes

import pytest

from flexbeam import runtime


def test_every_field_of_every_mirror_matches_c():
    lib = runtime.load_library()
    runtime.check_fields(lib)                      # raises on any difference
    names = set()
    off = ctypes.c_long()
    i = 0
    while (name := lib.flexbeam_layout_field(i, ctypes.byref(off))):
        names.add(name.decode())
        i += 1
    assert lib.flexbeam_layout_field(-1, None) is None
    assert len(names) == i == sum(len(c._fields_) for c in runtime.MIRRORS.values())


def _swapped(cls, a: str, b: str):
    fields = list(cls._fields_)
    ia = [f[0] for f in fields].index(a)
    ib = [f[0] for f in fields].index(b)
    fields[ia], fields[ib] = (b, fields[ib][1]), (a, fields[ia][1])
    return type(cls.__name__, (ctypes.Structure,), {"_fields_": fields})


@pytest.mark.parametrize("struct, a, b", [
    ("flexbeam_inner_params", "c1", "c2"),                   # two doubles: same size
    ("flexbeam_sim_params", "exact_velocity", "delay"),      # two ints
    ("flexbeam_estimator_params", "modes_limit", "input_limit"),
])
def test_two_swapped_fields_of_the_same_type_are_caught(struct, a, b):
    """Sizes cannot see a swap of two fields of the same type; the by-name check does."""
    lib = runtime.load_library()
    bad = dict(runtime.MIRRORS)
    bad[struct] = _swapped(runtime.MIRRORS[struct], a, b)
    assert ctypes.sizeof(bad[struct]) == ctypes.sizeof(runtime.MIRRORS[struct])
    with pytest.raises(runtime.RuntimeError_, match=rf"{struct}\.({a}|{b}) is at offset"):
        runtime.check_fields(lib, bad)


def test_a_field_missing_on_one_side_is_named():
    lib = runtime.load_library()
    bad = dict(runtime.MIRRORS)
    cls = runtime.MIRRORS["flexbeam_sim_state"]
    bad["flexbeam_sim_state"] = type("S", (ctypes.Structure,),
                                     {"_fields_": list(cls._fields_) + [("extra", ctypes.c_int)]})
    with pytest.raises(runtime.RuntimeError_, match="binding has flexbeam_sim_state.extra"):
        runtime.check_fields(lib, bad)
