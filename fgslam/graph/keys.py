"""The one place variable keys come from.

``X(k)`` receiver pose at snapshot k, ``B(k)`` receiver clock offset [m] at snapshot k, ``D(k)``
its drift [m/s] (when estimated), ``A(i)``
anchor (transmitter) pose of anchor id i, ``V(j)`` virtual anchor j, ``P(m)`` reflecting plane m,
``Q(0)`` the RSS model parameters [P0_dbm, η, loss_db].
"""

from __future__ import annotations

import gtsam
from gtsam.symbol_shorthand import A, B, D, P, Q, V, X

__all__ = ["A", "B", "D", "P", "Q", "V", "X", "index_of", "kind_of", "label"]


def kind_of(key: int) -> str:
    """The variable kind of a key: ``"X"``, ``"B"``, ``"D"``, ``"A"``, ``"V"``, ``"P"`` or
    ``"Q"``."""
    return chr(gtsam.Symbol(key).chr()).upper()


def index_of(key: int) -> int:
    """The index of a key (snapshot, anchor id, virtual-anchor number or face id)."""
    return int(gtsam.Symbol(key).index())


def label(key: int) -> str:
    """A key as people read it: ``"V3"``, ``"X120"``, ``"P2"``."""
    return f"{kind_of(key)}{index_of(key)}"
