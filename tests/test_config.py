"""Every config node checks its ranges when built in code, as when loaded from TOML."""

import dataclasses
import importlib
import pkgutil

import pytest

import alight
from alight.config import ConfigError, configclass, from_dict, param


def _config_classes():
    out = {}
    for m in pkgutil.walk_packages(alight.__path__, "alight."):
        if m.name.startswith(("alight.tests", "alight.bench")):
            continue
        mod = importlib.import_module(m.name)
        for obj in vars(mod).values():
            if (isinstance(obj, type) and dataclasses.is_dataclass(obj) and obj.__module__ == mod.__name__
                    and any("doc" in f.metadata for f in dataclasses.fields(obj))):
                out[f"{obj.__module__}.{obj.__qualname__}"] = obj
    return out


CLASSES = _config_classes()


def _violations(cls):
    """(field name, a value outside its declared range or choices) for each bounded field."""
    for f in dataclasses.fields(cls):
        m = f.metadata
        if m.get("choices") is not None:
            yield f.name, "<not a choice>"
        for key, bad in (("gt", lambda b: b), ("ge", lambda b: b - 1.0), ("lt", lambda b: b), ("le", lambda b: b + 1.0)):
            if m.get(key) is not None:
                v = bad(m[key])
                default = f.default if f.default is not dataclasses.MISSING else None
                if isinstance(default, tuple):
                    v = tuple(float(v) for _ in default) or (float(v),)   # an empty default: one element
                elif isinstance(default, int) and not isinstance(default, bool) and float(v).is_integer():
                    v = int(v)
                yield f.name, v
                break


def test_the_package_has_config_classes_and_all_use_the_one_mechanism():
    assert len(CLASSES) >= 30
    unchecked = [n for n, c in CLASSES.items() if not getattr(c.__post_init__, "_checks_fields", False)]
    assert not unchecked, f"config classes not built with @configclass: {unchecked}"


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_out_of_range_values_are_refused_in_code_naming_the_field(name):
    cls = CLASSES[name]
    cases = list(_violations(cls))
    for field_name, bad in cases:
        with pytest.raises(ConfigError) as e:
            cls(**{field_name: bad})
        assert e.value.key == field_name, (field_name, bad, str(e.value))


def test_issue_examples_and_nested_key_in_from_dict():
    from alight.detector.window import WindowConfig
    from alight.eval.score import ScoreConfig
    from alight.render.camera import CameraConfig

    for make, key in ((lambda: WindowConfig(pad_x=-1), "pad_x"), (lambda: ScoreConfig(match_px=-5), "match_px"),
                      (lambda: CameraConfig(fov_deg=0), "fov_deg")):
        with pytest.raises(ConfigError, match=key):
            make()


def test_subclass_inherits_the_check_once_and_keeps_its_own_post_init():
    calls = []

    @configclass
    class A:
        x: float = param(1.0, gt=0.0, doc="x")

        def __post_init__(self):
            calls.append("A")

    @configclass
    class B(A):
        y: float = param(2.0, le=5.0, doc="y")

    B()
    assert calls == ["A"]
    with pytest.raises(ConfigError, match="y: 6.0 is out of range"):
        B(y=6.0)
    with pytest.raises(ConfigError, match="x: 0.0 is out of range"):
        B(x=0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        B().x = 3.0


def test_from_dict_names_the_dotted_key_of_a_nested_node():
    @configclass
    class Inner:
        a: float = param(1.0, ge=0.0, doc="a")

    @configclass
    class Outer:
        inner: Inner = dataclasses.field(default_factory=Inner)

    with pytest.raises(ConfigError) as e:
        from_dict(Outer, {"inner": {"a": -1.0}})
    assert e.value.key == "inner.a"


# ------------------------------------------------------------------ fuzzing
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                     st.text(max_size=12))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(st.text(max_size=8), inner, max_size=3)),
                       max_leaves=8)


def _documents(cls):
    names = [f.name for f in dataclasses.fields(cls)]
    keys = st.one_of(st.sampled_from(names), st.text(max_size=10)) if names else st.text(max_size=10)
    return st.dictionaries(keys, _values, max_size=5)


@pytest.mark.parametrize("name", sorted(CLASSES))
def test_arbitrary_documents_give_a_config_error_naming_a_key_never_a_traceback(name):
    cls = CLASSES[name]

    @settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
    @given(_documents(cls))
    def check(doc):
        try:
            from_dict(cls, doc)
        except ConfigError as e:
            assert str(e) and (e.key or ":" in str(e)), (doc, str(e))

    check()


@settings(max_examples=60, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_toml_text_gives_a_config_error(text):
    from alight.config import loads_toml
    from alight.eval.loop import LandConfig

    try:
        loads_toml(LandConfig, text, "fuzz.toml")
    except ConfigError as e:
        assert str(e)
