"""Readable validation errors: one line per problem, naming the dotted field and its allowed range."""

from __future__ import annotations

import re

from pydantic import BaseModel, ValidationError

#: A model-level check names its field itself: ``"nests.positions: nest 1 at ..."``.
_NAMED = re.compile(r"^([A-Za-z_]\w*(?:\.[A-Za-z_]\w*)+): ")


class ConfigError(ValueError):
    """A configuration problem a user can fix; the CLI prints it and exits with code 2."""


def _field_range(model: type[BaseModel], loc: tuple) -> str | None:
    current: type[BaseModel] | None = model
    info = None
    for part in loc:
        if current is None or not isinstance(part, str) or part not in current.model_fields:
            return None
        info = current.model_fields[part]
        ann = info.annotation
        current = ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None
    if info is None:
        return None
    lo = hi = None
    lo_incl = hi_incl = True
    for meta in info.metadata:
        for attr, incl in (("ge", True), ("gt", False)):
            if getattr(meta, attr, None) is not None:
                lo, lo_incl = getattr(meta, attr), incl
        for attr, incl in (("le", True), ("lt", False)):
            if getattr(meta, attr, None) is not None:
                hi, hi_incl = getattr(meta, attr), incl
    if lo is None and hi is None:
        return None
    left = ("[" if lo_incl else "(") + (f"{lo:g}" if lo is not None else "-inf")
    right = (f"{hi:g}" if hi is not None else "inf") + ("]" if hi_incl else ")")
    return f"allowed {left}, {right}"


def _named_by_check(loc: tuple, msg: str) -> tuple[tuple, str] | None:
    """A model validator's message that starts with the dotted field it refuses (``nests.count: ...``),
    raised at ``loc`` (the model holding it, or the top): the field's full location and the rest of the
    message.  The message's first part is the model's own name (``nests``) or the top model's field."""
    named = _NAMED.match(msg)
    if named is None:
        return None
    parts = tuple(named.group(1).split("."))
    if loc and loc[-1] != parts[0]:
        return None
    return (*loc[:-1], *parts), msg[named.end() :]


def format_validation_error(exc: ValidationError, model: type[BaseModel], prefix: str = "") -> str:
    lines = []
    for err in exc.errors():
        loc = tuple(p for p in err["loc"] if p != "__root__")
        msg = err["msg"].removeprefix("Value error, ")
        named = _named_by_check(loc, msg) if err["type"] == "value_error" else None
        shown = named[0] if named else loc
        if named:
            msg = named[1]
        name = prefix + ".".join(str(p) for p in shown) if shown else (prefix.rstrip(".") or model.__name__)
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif "input" in err and not isinstance(err["input"], dict) and err["type"] != "missing":
            msg = f"{msg} (got {err['input']!r})"
        rng = _field_range(model, loc)
        if rng and err["type"] not in ("extra_forbidden", "missing"):
            msg = f"{msg}; {rng}"
        lines.append(f"{name}: {msg}")
    return "\n".join(lines)
