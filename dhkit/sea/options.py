"""The ``--sea`` text: a sea state and its seed (``hs=2.5,tp=9[,...][,seed=1]``) or a vessel FMU (``fmu=...``)."""

from __future__ import annotations

from dataclasses import dataclass

from dhkit.sea.errors import SeaStateError
from dhkit.sea.spectrum import SeaState

DEFAULT_SEED = 1  # the wave record's seed when ``seed=`` is not given


@dataclass(frozen=True)
class SeaOption:
    """One ``--sea`` value: ``state`` and ``seed`` of a JONSWAP sea, or ``fmu`` (the whole
    ``fmu=FILE[,map=...]`` text, read by :func:`dhkit.fmi.seafmu.motion_from_spec`) with ``state`` None."""

    state: SeaState | None
    seed: int = DEFAULT_SEED
    fmu: str | None = None

    def describe(self) -> str:
        """``Hs 2.5 m, Tp 9 s, seed 1`` (a sea state; an FMU describes itself when it is loaded)."""
        if self.state is None:
            return f"the vessel FMU {self.fmu}"
        return f"Hs {self.state.hs:g} m, Tp {self.state.tp:g} s, seed {self.seed}"


def parse_sea_option(text: str) -> SeaOption:
    """``hs=2.5,tp=9[,gamma=3.3][,heading=150][,spread=4][,seed=1]`` or ``fmu=FILE.fmu[,map=...]``.

    The seed (the last ``seed=`` given) is a whole number >= 0 (numpy's seeds are non-negative); the rest
    is :meth:`SeaState.parse`'s. Raises :class:`SeaStateError` naming the field.
    """
    if text.strip().lower().startswith("fmu="):
        return SeaOption(state=None, fmu=text)
    parts = [p for p in text.split(",") if not p.strip().lower().startswith("seed=")]
    seeds = [p.split("=", 1)[1].strip() for p in text.split(",") if p.strip().lower().startswith("seed=")]
    seed = DEFAULT_SEED
    if seeds:
        try:
            seed = int(seeds[-1])
        except ValueError:
            raise SeaStateError(f"'{seeds[-1]}' is not an integer", field="sea seed") from None
        if seed < 0:
            raise SeaStateError(f"'{seeds[-1]}' must be an integer >= 0", field="sea seed")
    return SeaOption(state=SeaState.parse(",".join(parts)), seed=seed)
