"""The documented parameters match the signatures (in the style of python-control's
``docstrings_test.py``).

For every public function and class of the modules below (their ``__all__``):

- there is a docstring;
- a function's or class's numpydoc ``Parameters`` section names exactly the parameters of its
  signature (for a class, of its constructor; ``self`` and ``**kwargs`` aside; ``*maps`` is
  documented as ``*maps``), in the same order;
- every module-level function and every class with constructor parameters has such a section;
- a public method that has a ``Parameters`` section documents exactly its parameters too.

The modules are the planner's (owned by the core of the package); other packages' modules
join the list when they keep to the same rule.
"""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

MODULES = ["splinecas.aircraft", "splinecas.flatness", "splinecas.splines",
           "splinecas.profile", "splinecas.candidates", "splinecas.cost", "splinecas.solver",
           "splinecas.kernels", "splinecas.planner", "splinecas.obstacles"]
EXTRA = [("splinecas.simulation", "fly_segment"), ("splinecas.simulation", "TrackingGains")]


def documented_parameters(doc: str) -> list[str] | None:
    """Names in the numpydoc ``Parameters`` section, in order (None without one)."""
    lines = inspect.cleandoc(doc).splitlines()
    for i, line in enumerate(lines[:-1]):
        if line.strip() == "Parameters" and set(lines[i + 1].strip()) == {"-"}:
            break
    else:
        return None
    names: list[str] = []
    for line in lines[i + 2:]:
        if not line.strip():
            continue
        if not line.startswith(" "):  # an entry (or the next section's title)
            if re.fullmatch(r"[A-Z][A-Za-z ]+", line.strip()):
                nxt = lines[lines.index(line) + 1] if line in lines else ""
                if set(nxt.strip()) == {"-"}:
                    break
            head = line.split(" : ")[0] if " : " in line else line.strip()
            names += [n.strip().lstrip("*") for n in head.split(",") if n.strip()]
    return names


def signature_parameters(obj) -> list[str]:
    sig = inspect.signature(obj)
    return [p.name for p in sig.parameters.values()
            if p.name not in ("self", "cls") and p.kind != p.VAR_KEYWORD]


def public_objects():
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name in module.__all__:
            obj = getattr(module, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                yield f"{module_name}.{name}", obj
    for module_name, name in EXTRA:
        yield f"{module_name}.{name}", getattr(importlib.import_module(module_name), name)


OBJECTS = dict(public_objects())


def test_the_modules_export_something():
    assert len(OBJECTS) > 40


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_documented_parameters_match_the_signature(name):
    obj = OBJECTS[name]
    assert obj.__doc__ and obj.__doc__.strip(), f"{name}: no docstring"
    if inspect.isclass(obj):
        if issubclass(obj, tuple) or issubclass(obj, BaseException) or _is_enum(obj):
            return  # NamedTuples document attributes; enums and errors take no parameters
        expected = signature_parameters(obj)
    else:
        expected = signature_parameters(obj)
    documented = documented_parameters(obj.__doc__)
    if expected:
        assert documented is not None, f"{name}: no Parameters section for {expected}"
        assert documented == expected, f"{name}: documents {documented}, takes {expected}"
    else:
        assert not documented, f"{name}: documents {documented}, takes none"
    if inspect.isclass(obj):
        for meth_name, meth in vars(obj).items():
            if meth_name.startswith("_") or not inspect.isfunction(meth) or not meth.__doc__:
                continue
            documented = documented_parameters(meth.__doc__)
            if documented is not None:
                assert documented == signature_parameters(meth), (
                    f"{name}.{meth_name}: documents {documented}, "
                    f"takes {signature_parameters(meth)}")


def _is_enum(cls) -> bool:
    import enum

    return issubclass(cls, enum.Enum)


def test_the_parser_sees_parameters_and_stops_at_the_next_section():
    doc = """Summary.

    Parameters
    ----------
    a, b : float
        Two numbers.
    c : int, optional
        A third.

    Returns
    -------
    d : float
    """
    assert documented_parameters(doc) == ["a", "b", "c"]
    assert documented_parameters("No sections.") is None
