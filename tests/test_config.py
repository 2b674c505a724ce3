import pytest

from stages import config
from stages.errors import UsageError

DEFAULTS = {"lr": 1e-3, "epochs": 10, "name": "x", "flag": False, "sub": {"a": 1.0, "b": [1, 2]}, "open": {}}


def test_merge_and_types():
    cfg = config.merge(DEFAULTS, {"lr": 2, "sub": {"a": 3}, "open": {"anything": 1}})
    assert cfg["lr"] == 2.0 and isinstance(cfg["lr"], float)
    assert cfg["sub"] == {"a": 3.0, "b": [1, 2]} and cfg["open"] == {"anything": 1}
    assert DEFAULTS["lr"] == 1e-3  # defaults untouched


@pytest.mark.parametrize(
    "override, message",
    [
        ({"nope": 1}, "unknown config key 'nope'; allowed here: epochs, flag, lr, name, open, sub"),
        ({"sub": {"c": 1}}, "unknown config key 'sub.c'"),
        ({"epochs": 1.5}, "'epochs' must be an integer"),
        ({"lr": "fast"}, "'lr' must be a number"),
        ({"lr": float("nan")}, "'lr' must be a finite number"),
        ({"flag": 1}, "'flag' must be true or false"),
        ({"sub": {"b": [1, float("inf")]}}, "must be finite"),
    ],
)
def test_merge_errors(override, message):
    with pytest.raises(UsageError, match=message.replace("(", r"\(").replace("[", r"\[")):
        config.merge(DEFAULTS, override)


def test_parse_set_and_resolve(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("lr: 0.5\nsub:\n  a: 2\n")
    cfg = config.resolve(DEFAULTS, config_file=f, sets=["sub.b=[3, 4]", "name=hello"], options={"epochs": 3, "lr": None})
    assert cfg["lr"] == 0.5 and cfg["sub"] == {"a": 2.0, "b": [3, 4]} and cfg["name"] == "hello" and cfg["epochs"] == 3
    # 1e-3 is a number (YAML 1.2, JSON), though PyYAML's YAML 1.1 reads it as a string
    f.write_text("lr: 1e-3\nsub:\n  b: [2E+1, 1e3x]\nname: 5e-1\n")
    assert config.load_file(f) == {"lr": 0.001, "sub": {"b": [20.0, "1e3x"]}, "name": 0.5}
    assert config.parse_set(["lr=-1e-9", "sub.b=[1e2, 3]", "name=1e"]) == {"lr": -1e-9, "sub": {"b": [100.0, 3]}, "name": "1e"}
    assert config.resolve(DEFAULTS, sets=["lr=2.5e-4"])["lr"] == 2.5e-4
    with pytest.raises(UsageError, match="KEY=VALUE"):
        config.parse_set(["novalue"])
    with pytest.raises(UsageError, match="finite"):
        config.parse_set(["lr=nan"])


def test_bad_files(tmp_path):
    with pytest.raises(UsageError, match="does not exist"):
        config.load_file(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(UsageError, match="not valid YAML"):
        config.load_file(bad)
    nan = tmp_path / "nan.json"
    nan.write_text('{"lr": NaN}')
    with pytest.raises(UsageError, match="finite"):
        config.load_file(nan)
