"""``--set`` overrides: nested keys, and errors that name the ``--set`` and its value (not the config file)."""

from __future__ import annotations

import pytest

from navsvc.config import config_from_dict
from navsvc.errors import ConfigError
from navsvc.overrides import apply_overrides, build_with_overrides, parse_override


def test_values_are_toml_or_bare_strings():
    assert parse_override("estimator.accel_psd=3") == (["estimator", "accel_psd"], 3)
    assert parse_override("outputs.enabled=['odometry']") == (["outputs", "enabled"], ["odometry"])
    assert parse_override("localizer.name=sift") == (["localizer", "name"], "sift")
    assert parse_override("localizer.options.weights=/w/osfpi.pt") == (["localizer", "options", "weights"],
                                                                       "/w/osfpi.pt")


@pytest.mark.parametrize("item", ["estimator", "estimator.accel_psd", ".x=1", "a..b=1", "=3"])
def test_malformed_items_are_named(item):
    with pytest.raises(ConfigError, match=r"--set: expected SECTION.KEY=VALUE .*got " + repr(item).replace(".", r"\.")):
        parse_override(item)


def test_nested_keys_create_tables_and_leave_the_input_alone():
    data = {"localizer": {"name": "osfpi", "options": {"arch": "osfpi_s"}}}
    out = apply_overrides(data, ["localizer.options.weights=w.pt", "a.b.c=1"])
    assert out == {"localizer": {"name": "osfpi", "options": {"arch": "osfpi_s", "weights": "w.pt"}},
                   "a": {"b": {"c": 1}}}
    assert data == {"localizer": {"name": "osfpi", "options": {"arch": "osfpi_s"}}}
    with pytest.raises(ConfigError, match=r"--set localizer.name.x=1: localizer.name is not a table in the config, "
                                          r"got 'osfpi'"):
        apply_overrides(data, ["localizer.name.x=1"])


def test_nested_localizer_options_reach_the_config():
    cfg = build_with_overrides({}, ["localizer.name=osfpi", "localizer.options.weights=/w/osfpi.pt"], "config",
                               config_from_dict)
    assert cfg.localizer.name == "osfpi" and cfg.localizer.options == {"weights": "/w/osfpi.pt"}


def test_a_bad_value_names_the_set_not_the_file():
    with pytest.raises(ConfigError) as err:
        build_with_overrides({"estimator": {"accel_psd": 2.0}}, ["estimator.accel_psd=abc"], "site.toml",
                             config_from_dict)
    msg = str(err.value)
    assert msg == "--set estimator.accel_psd=abc [estimator]: accel_psd must be float, got 'abc'", msg
    assert "site.toml" not in msg


def test_the_file_is_blamed_for_its_own_error():
    with pytest.raises(ConfigError, match=r"^site.toml \[estimator\]: accel_psd must be float, got 'x'"):
        build_with_overrides({"estimator": {"accel_psd": "x"}}, ["estimator.accel_psd=abc"], "site.toml",
                             config_from_dict)


def test_an_override_repaired_by_a_later_one_is_not_blamed():
    # search_side_m above the default max_search_side_m is fine once the maximum follows; the bad value is last
    sets = ["estimator.search_side_m=700", "estimator.max_search_side_m=800", "estimator.accel_psd=abc"]
    with pytest.raises(ConfigError, match=r"^--set estimator.accel_psd=abc \[estimator\]: accel_psd must be float"):
        build_with_overrides({}, sets, "config", config_from_dict)
    cfg = build_with_overrides({}, sets[:2], "config", config_from_dict)
    assert (cfg.estimator.search_side_m, cfg.estimator.max_search_side_m) == (700.0, 800.0)


def test_the_cli_names_the_set(capsys, tmp_path):
    from navsvc.cli import main

    cfg = tmp_path / "site.toml"
    cfg.write_text("[estimator]\naccel_psd = 2.0\n")
    assert main(["run", "--config", str(cfg), "--set", "estimator.accel_psd=abc", "--print-config"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "navsvc: error: --set estimator.accel_psd=abc [estimator]: accel_psd must be float, got 'abc'"
    assert main(["run", "--set", "localizer.options.weights=/w/osfpi.pt", "--print-config"]) == 0
    assert 'weights = "/w/osfpi.pt"' in capsys.readouterr().out
