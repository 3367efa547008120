"""The examples run and do what they say."""

from __future__ import annotations


def test_compose_custom_ocp(load_example):
    ex = load_example("compose_custom_ocp")
    out = ex.main(verbose=False)
    assert set(out) == {"mppi", "shooting"}
    for name, r in out.items():
        msg = f"{name}: {r}"
        assert r["compilations"] == 1, msg  # the whole closed loop is one structure
        assert r["v_before"] > ex.V_CRUISE - 1.0, msg  # cruises before the zone
        assert r["v_entry"] < ex.V_MAX + 0.5, msg  # slowed down *before* entering
        assert r["v_max_in_zone"] < ex.V_MAX + 0.5, msg  # holds the limit inside
        assert r["x_end"] > ex.ZONE[1] and r["v_end"] > ex.V_MAX + 1.0, msg  # speeds up after
        assert r["max_abs_y"] < 1.5, msg  # stays in its lane meanwhile
        # Only the zone's soft limit may be exceeded, and only slightly (penalty form).
        assert r["max_violation"] < 0.5, msg
