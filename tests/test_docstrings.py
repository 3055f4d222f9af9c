"""Every public function and class has a numpydoc docstring, as python-control checks for its own.

"Public" means listed in a flatlab module's ``__all__``. A function needs a
``Parameters`` section naming every parameter of its signature (several may share
a line, ``t0, tf : float``; ``*args``/``**kwargs`` as ``**kwargs``) and a
``Returns`` (or ``Yields``) section unless it is annotated ``-> None``. A class
needs a ``Parameters`` section for the arguments of its constructor (a dataclass
may document its fields as ``Attributes``).
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import re

import pytest

import flatlab


def _modules():
    names = ["flatlab"]
    for info in pkgutil.walk_packages(flatlab.__path__, "flatlab."):
        names.append(info.name)
    return sorted(names)


def _public():
    out = []
    for modname in _modules():
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if inspect.isfunction(obj) or inspect.isclass(obj):
                if getattr(obj, "__module__", "").startswith("flatlab"):
                    out.append((f"{obj.__module__}.{obj.__qualname__}", obj))
    return sorted(dict(out).items())


PUBLIC = _public()


def _section(doc: str, title: str) -> str | None:
    """Body of a numpydoc section (up to the next section header), or None."""
    m = re.search(
        rf"^{title}\n-{{{len(title)}}}\n(.*?)(?=^\w[\w ]*\n-{{3,}}\n|\Z)", doc, re.M | re.S
    )
    return None if m is None else m.group(1)


def _documented(section: str) -> set[str]:
    names = set()
    for line in section.splitlines():
        if line and not line[0].isspace():
            head = line.split(" : ")[0].rstrip(":")
            names.update(n.strip() for n in head.split(","))
    return names


def _signature_params(obj) -> list[str]:
    target = obj.__init__ if inspect.isclass(obj) else obj
    try:
        sig = inspect.signature(target)
    except (TypeError, ValueError):
        return []
    out = []
    for p in sig.parameters.values():
        if p.name in ("self", "cls"):
            continue
        if p.kind is p.VAR_POSITIONAL:
            out.append("*" + p.name)
        elif p.kind is p.VAR_KEYWORD:
            out.append("**" + p.name)
        else:
            out.append(p.name)
    return out


def test_public_objects_found():
    names = {name for name, _ in PUBLIC}
    assert len(PUBLIC) > 100
    for expected in (
        "flatlab.flatness.UnicycleFlatSystem",
        "flatlab.ctsys.formation_closed_loop",
        "flatlab.trajectory.rest_to_rest",
        "flatlab.tracking.Gains",
    ):
        assert expected in names


@pytest.mark.parametrize("name, obj", PUBLIC, ids=[n for n, _ in PUBLIC])
def test_numpydoc_sections(name, obj):
    doc = inspect.getdoc(obj)
    assert doc, f"{name} has no docstring"
    params = _signature_params(obj)
    if inspect.isclass(obj) and (obj.__init__ is object.__init__
                                 or getattr(obj, "_is_protocol", False)):
        params = []  # no constructor of its own (a Protocol is an interface)
    if params:
        section = _section(doc, "Parameters")
        if section is None and inspect.isclass(obj):  # a dataclass documents its fields
            section = _section(doc, "Attributes")
        assert section is not None, f"{name}: no 'Parameters' section"
        missing = [p for p in params if p not in _documented(section)]
        assert not missing, f"{name}: parameters not documented: {missing}"
    if inspect.isfunction(obj):
        ann = inspect.signature(obj).return_annotation
        if ann not in (None, "None"):
            assert _section(doc, "Returns") is not None or _section(doc, "Yields") is not None, (
                f"{name}: no 'Returns' section"
            )
