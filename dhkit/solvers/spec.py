"""The one solver-spec syntax, ``NAME:KEY=VALUE,...``: parsed, and typed by each parameter's default.

Every command (``--solver``), study files, FMUs and reports read a solver and its parameters through
:func:`solver_spec`; ``true``/``false``/``none`` are booleans and None, numbers take the type of the
parameter's default, and a bad value names the parameter, the expected type and the default.
"""

from __future__ import annotations

import ast
import inspect

from dhkit.errors import InvalidParameterError
from dhkit.solvers.base import get_solver_class


def parse_solver_spec(spec: str) -> tuple[str, dict]:
    """``"ga:refresh=False,population_size=60"`` -> ``("ga", {...})``; values are Python literals.

    ``true``/``false``/``none``/``null`` in any case are booleans and None; a value that is not a
    literal stays a string. :func:`coerce_params` then converts by the parameter's default type.
    """
    name, _, rest = spec.partition(":")
    params: dict = {}
    for item in filter(None, (p.strip() for p in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise InvalidParameterError(f"solver spec '{spec}': '{item}' is not KEY=VALUE "
                                        "(e.g. ga:refresh=false,population_size=60)")
        params[key.strip()] = parse_value(value)
    if not name.strip():
        raise InvalidParameterError(f"solver spec '{spec}' has no solver name (e.g. ga:refresh=false)")
    return name.strip(), params


def parse_value(text: str):
    """``"60"`` -> 60, ``"0.5"`` -> 0.5, ``"False"``/``"false"`` -> False, ``"none"`` -> None, else the text."""
    text = text.strip()
    lowered = {"true": "True", "false": "False", "none": "None", "null": "None"}.get(text.lower(), text)
    try:
        value = ast.literal_eval(lowered)
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return text
    return value if isinstance(value, (bool, int, float, type(None))) else text


def parameter_types(name) -> dict[str, tuple]:
    """The keyword parameters of solver ``name`` (or class): ``{key: (default, annotation text)}``."""
    cls = name if isinstance(name, type) else get_solver_class(name)
    out: dict[str, tuple] = {}
    for klass in cls.__mro__:  # a subclass's own default wins over its base's (GA's time_limit)
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        try:
            sig = inspect.signature(init)
        except (TypeError, ValueError):
            continue
        for p in sig.parameters.values():
            if p.kind is p.KEYWORD_ONLY or (p.kind is p.POSITIONAL_OR_KEYWORD and p.default is not p.empty):
                out.setdefault(p.name, (p.default, str(p.annotation)))
    return out


def _kinds(default, annotation: str) -> set[type]:
    """The types a parameter accepts, from its default's type and its annotation's text."""
    kinds = {type(default)} if default is not None else set()
    for word, kind in (("bool", bool), ("int", int), ("float", float), ("str", str), ("None", type(None))):
        if word in annotation.replace("Optional", "None"):
            kinds.add(kind)
    if default is None:
        kinds.add(type(None))
    return kinds


def coerce_params(name, params: dict) -> dict:
    """``params`` converted to the type of each parameter's default (``3`` -> ``3.0`` for a float).

    Raises :class:`InvalidParameterError` naming the parameter, the value, the expected type and the
    default. Unknown names pass through: :func:`dhkit.solvers.make_solver` reports them.
    """
    known = parameter_types(name)
    label = name if isinstance(name, str) else getattr(name, "name", name.__qualname__)
    out = {}
    for key, value in params.items():
        if key not in known:
            out[key] = value
            continue
        default, annotation = known[key]
        kinds = _kinds(default, annotation)
        if not kinds - {type(None)}:  # no type information: keep the literal as given
            out[key] = value
            continue
        converted = _convert(value, kinds)
        if converted is _INVALID:
            wanted = " or ".join(sorted(_KIND_WORDS[k] for k in kinds if k in _KIND_WORDS))
            raise InvalidParameterError(f"solver '{label}': {key}={value!r} is not {wanted} "
                                        f"(default {default!r})")
        out[key] = converted
    return out


_INVALID = object()
_KIND_WORDS = {bool: "true/false", int: "an integer", float: "a number", str: "text", type(None): "none"}


def _convert(value, kinds: set[type]):
    if value is None:
        return None if type(None) in kinds else _INVALID
    if isinstance(value, bool):
        return value if bool in kinds else _INVALID
    if isinstance(value, int):
        if int in kinds:
            return value
        return float(value) if float in kinds else _INVALID
    if isinstance(value, float):
        if float in kinds:
            return value
        if int in kinds and value.is_integer():
            return int(value)
        return _INVALID
    return value if str in kinds else _INVALID


def spec_with_weights(spec: str, weights) -> str:
    """``spec`` with ``weights=W_X;W_Y;W_Z`` added (the per-axis weights of the task-oriented cost), so
    that the run's label records them: ``spec_with_weights("dls", (1, 1, 4))`` -> ``"dls:weights=1;1;4"``."""
    text = weights if isinstance(weights, str) else ";".join(f"{float(w):g}" for w in weights)
    return f"{spec}{',' if ':' in spec else ':'}weights={text}"


def solver_spec(spec: str) -> tuple[str, dict]:
    """:func:`parse_solver_spec` then :func:`coerce_params`: ``"ga:population_size=60"`` -> ``("ga", {...})``."""
    name, params = parse_solver_spec(spec)
    return name, coerce_params(name, params)


def weights_params(text: str | None, option: str = "--weights") -> dict:
    """``W_X,W_Y,W_Z`` -> ``{"weights": "w_x;w_y;w_z"}`` for the solver (``{}`` for None): the form
    ``NAME:weights=1;1;4`` takes, so that report labels and folders name the weights.

    Raises :class:`InvalidParameterError` for anything but 3 positive finite numbers.
    """
    if text is None:
        return {}
    from dhkit.solvers.base import parse_weights

    return {"weights": ";".join(f"{w:g}" for w in parse_weights(text, option))}


def spec_with_params(spec: str, extra: list[str] | None = None, option: str = "--param") -> tuple[str, dict]:
    """``NAME:K=V,...`` plus ``K=V`` items (``--param``) -> ``(name, params)`` typed by the defaults."""
    name, params = parse_solver_spec(spec)
    for item in extra or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise InvalidParameterError(f"{option} '{item}' is not KEY=VALUE (or write --solver {name}:KEY=VALUE)")
        params[key.strip()] = parse_value(raw)
    return name, coerce_params(name, params)
