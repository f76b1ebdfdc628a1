"""Loading validates every field: each bad case must give one ConfigError naming file, field and value."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from host.model import builtin_arms, load_arm, parse_morphology
from host.model.morphology_file import ARMS_DIR
from umarm_errors import ConfigError

BASELINE = ARMS_DIR / "baseline.toml"


def _data() -> dict[str, Any]:
    return tomllib.loads(BASELINE.read_text())


def _parse(mutate) -> str:
    data = copy.deepcopy(_data())
    mutate(data)
    with pytest.raises(ConfigError) as info:
        parse_morphology(data, "arms/broken.toml")
    return str(info.value)


def test_shipped_arms_load_with_the_documented_sizes() -> None:
    assert {"baseline", "s_curve"} <= set(builtin_arms())
    for name in ("baseline", "s_curve"):
        arm = load_arm(name)
        assert 0.9 <= arm.morph.total_length_m <= 1.4
        assert 1.8 <= arm.morph.total_mass_kg <= 2.5
        assert arm.morph.p_min_pa.shape == (24,) and arm.morph.q_max.shape == (12,)
        assert np.all(arm.morph.q_min < arm.morph.q_max)


def test_load_by_path_equals_load_by_name(tmp_path: Path) -> None:
    path = tmp_path / "copy.toml"
    path.write_text(BASELINE.read_text())
    q = np.linspace(-0.3, 0.3, 12)
    np.testing.assert_array_equal(load_arm(path).fk(q)[1], load_arm("baseline").fk(q)[1])


def test_missing_field_names_file_and_field() -> None:
    msg = _parse(lambda d: d["links"][2].pop("mass_kg"))
    assert "arms/broken.toml" in msg and "links[2].mass_kg" in msg and "missing" in msg


def test_missing_top_level_section() -> None:
    msg = _parse(lambda d: d.pop("muscle_types"))
    assert "arms/broken.toml" in msg and "muscle_types" in msg and "missing" in msg


def test_wrong_type_names_value() -> None:
    msg = _parse(lambda d: d["links"][1].update(length_m="long"))
    assert "links[1].length_m" in msg and "'long'" in msg and "positive number" in msg


def test_wrong_vector_length() -> None:
    msg = _parse(lambda d: d["ujoints"][3].update(pulley_radius_m=[0.018]))
    assert "ujoints[3].pulley_radius_m" in msg and "[0.018]" in msg and "2 numbers" in msg


def test_boolean_is_not_a_number() -> None:
    msg = _parse(lambda d: d["links"][0].update(mass_kg=True))
    assert "links[0].mass_kg" in msg and "True" in msg


@pytest.mark.parametrize("value", [0.0, -0.14])
def test_non_positive_length(value: float) -> None:
    msg = _parse(lambda d: d["links"][3].update(length_m=value))
    assert "links[3].length_m" in msg and repr(value) in msg and "positive" in msg


def test_non_positive_muscle_parameter() -> None:
    msg = _parse(lambda d: d["muscle_types"]["standard"].update(fiber_turns_N=-1.0))
    assert "muscle_types.standard.fiber_turns_N" in msg and "-1.0" in msg


def test_joint_min_above_max() -> None:
    msg = _parse(lambda d: d["ujoints"][1].update(q_min_rad=[-0.7, 0.8]))
    assert "ujoints[1].q_min_rad[1]" in msg and "0.8" in msg and "q_max_rad[1]" in msg


def test_pressure_min_above_max() -> None:
    msg = _parse(lambda d: d["ujoints"][4].update(p_min_kPa=450.0))
    assert "ujoints[4].p_min_kPa" in msg and "450.0" in msg and "p_max_kPa" in msg


def test_unknown_key_in_table() -> None:
    msg = _parse(lambda d: d["links"][5].update(lenght_m=0.1))
    assert "links[5].lenght_m" in msg and "unknown key" in msg and "0.1" in msg


def test_unknown_top_level_key() -> None:
    msg = _parse(lambda d: d.update(colour="red"))
    assert "colour" in msg and "unknown key" in msg and "'red'" in msg


def test_wrong_number_of_links() -> None:
    msg = _parse(lambda d: d["links"].pop())
    assert "links" in msg and "6 entries" in msg and "exactly 7" in msg


def test_unknown_muscle_type_reference() -> None:
    msg = _parse(lambda d: d["ujoints"][0].update(muscle="giant"))
    assert "ujoints[0].muscle" in msg and "'giant'" in msg and "standard" in msg


def test_routing_that_would_slacken_a_muscle_is_rejected() -> None:
    msg = _parse(lambda d: d["ujoints"][2].update(pulley_radius_m=[0.08, 0.018]))
    assert "ujoints[2].pulley_radius_m[0]" in msg and "0.08" in msg and "B/sqrt(3)" in msg


def test_non_psd_inertia() -> None:
    msg = _parse(lambda d: d["links"][1].update(inertia_kg_m2=[1e-3, -1e-3, 1e-3]))
    assert "links[1].inertia_kg_m2" in msg and "positive" in msg


def test_bad_toml_syntax_names_the_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("name = \n")
    with pytest.raises(ConfigError, match=r"bad\.toml: not valid TOML"):
        load_arm(path)


def test_file_error_names_the_real_path(tmp_path: Path) -> None:
    path = tmp_path / "neg.toml"
    path.write_text(BASELINE.read_text().replace("length_m = 0.17", "length_m = -0.17", 1))
    with pytest.raises(ConfigError) as info:
        load_arm(path)
    assert str(path) in str(info.value) and "links[2].length_m = -0.17" in str(info.value)


def test_unknown_arm_name() -> None:
    with pytest.raises(ConfigError, match=r"no such morphology file.*baseline"):
        load_arm("spaghetti")
