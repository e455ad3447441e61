"""Fixtures of the loop stage's tests."""

import pytest

from toolkit import Element, Plant


@pytest.fixture(scope="session")
def odd_plant():
    """3x3 with a biproper element, a second-order element, a zero path and fractional delays."""
    E = Element.from_lags
    return Plant(((E(1.0, [5.0], [], 0.37), E(-0.4, [3.0, 2.0], [], 1.1), Element(0.0)),
                  (E(0.3, [4.0], [2.0], 0.5), Element(0.8, (1.0,), (4.0, 1.6, 1.0), 0.2), E(0.2, [6.0], [], 0.9)),
                  (Element(0.0), E(0.5, [2.0], [], 0.3), E(1.2, [3.0], [], 0.25))),
                 name="odd", horizon=20.0)
