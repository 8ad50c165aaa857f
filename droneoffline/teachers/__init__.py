"""Teachers named by spec strings: ``pid``, ``pid:std=0.1``, ``random``."""

from __future__ import annotations

import pickle
from collections.abc import Callable
from pathlib import Path

from droneoffline.errors import DroneOfflineError
from droneoffline.teachers.base import Teacher
from droneoffline.teachers.pid import PIDTeacher
from droneoffline.teachers.random import RandomTeacher


class TeacherSpecError(DroneOfflineError):
    """A teacher spec string that names no teacher or has malformed arguments."""


def _number(spec: str, key: str, value: str) -> float:
    try:
        return float(value)
    except ValueError:
        raise TeacherSpecError(
            f"malformed teacher spec {spec!r}: {key} must be a number, got {value!r}"
        ) from None


def _parse_kwargs(
    spec: str, args: str, allowed: dict[str, Callable[[str, str, str], object]]
) -> dict[str, object]:
    out: dict[str, object] = {}
    if not args:
        return out
    for item in args.split(","):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise TeacherSpecError(f"malformed teacher spec {spec!r}: expected key=value, got {item!r}")
        if key not in allowed:
            raise TeacherSpecError(
                f"malformed teacher spec {spec!r}: unknown argument {key!r}; valid: {', '.join(allowed)}"
            )
        if key in out:
            raise TeacherSpecError(f"malformed teacher spec {spec!r}: {key!r} is given twice")
        out[key] = allowed[key](spec, key, value.strip())
    return out


def _make_pid(spec: str, args: str) -> Teacher:
    kwargs = _parse_kwargs(spec, args, {"std": _number, "action_scale": _number})
    try:
        return PIDTeacher(**kwargs)  # type: ignore[arg-type]
    except ValueError as err:
        raise TeacherSpecError(f"malformed teacher spec {spec!r}: {err}") from None


def _make_random(spec: str, args: str) -> Teacher:
    if args:
        raise TeacherSpecError(f"malformed teacher spec {spec!r}: random takes no arguments")
    return RandomTeacher()


#: The SAC teachers that ship with the package (``sac:hover``): policy weights, one file each.
SHIPPED_DIR = Path(__file__).resolve().parent / "shipped"


def shipped_sac_teachers() -> list[str]:
    """The names ``sac:NAME`` takes without a path: the shipped policies."""
    return sorted(p.stem for p in SHIPPED_DIR.glob("*.pt"))


def _sac_path(spec: str, args: str) -> Path:
    """``sac:NAME`` (no ``/``, no file suffix) is a shipped policy; anything else is a path."""
    if "/" in args or Path(args).suffix:
        return Path(args)
    path = SHIPPED_DIR / f"{args}.pt"
    if not path.exists():
        have = shipped_sac_teachers()
        raise TeacherSpecError(
            f"no shipped SAC teacher {args!r} in spec {spec!r}; shipped: {', '.join(have) or 'none'} "
            "(or give sac:PATH to a checkpoint)"
        )
    return path


def _make_sac(spec: str, args: str) -> Teacher:
    if not args:
        raise TeacherSpecError(f"malformed teacher spec {spec!r}: expected sac:NAME or sac:PATH")
    path = _sac_path(spec, args)
    from droneoffline.teachers.sac import SACTeacher  # noqa: PLC0415  (torch: slow to import)

    try:
        return SACTeacher(path, spec=spec if path.parent == SHIPPED_DIR else None)
    except (OSError, ValueError, KeyError, RuntimeError, EOFError, TypeError, pickle.UnpicklingError) as err:
        raise TeacherSpecError(f"teacher spec {spec!r} does not load: {err or type(err).__name__}") from None


_FACTORIES: dict[str, Callable[[str, str], Teacher]] = {
    "pid": _make_pid,
    "random": _make_random,
    "sac": _make_sac,
}
TEACHERS: tuple[str, ...] = tuple(_FACTORIES)


def register_teacher(name: str, factory: Callable[[str, str], Teacher]) -> None:
    """Add a teacher kind; ``factory(spec, args)`` gets the whole spec and the part after ':'."""
    _FACTORIES[name] = factory


def make_teacher(spec: str) -> Teacher:
    """Build a teacher from its spec string, ``NAME`` or ``NAME:ARGS``."""
    name, _, args = spec.strip().partition(":")
    factory = _FACTORIES.get(name)
    if factory is None:
        raise TeacherSpecError(f"unknown teacher {name!r} in spec {spec!r}; valid: {', '.join(_FACTORIES)}")
    return factory(spec, args)


__all__ = [
    "TEACHERS",
    "PIDTeacher",
    "RandomTeacher",
    "Teacher",
    "TeacherSpecError",
    "make_teacher",
    "register_teacher",
    "shipped_sac_teachers",
]
