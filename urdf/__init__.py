"""URDF robot descriptions shipped with the package."""

from pathlib import Path

DIR = Path(__file__).resolve().parent


def path(name: str = "khepera.urdf") -> str:
    """Absolute path of a shipped URDF file."""
    p = DIR / name
    if not p.is_file():
        raise FileNotFoundError(f"no URDF file {name!r} in {DIR}")
    return str(p)
