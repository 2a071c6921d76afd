"""`TrackerConfig`'s playback rates are checked when the config is made."""

import pytest

from aspace_jax.tracker import (
    TrackerConfig,
)


def test_rates_config_is_checked():
    for bad in ((), (0,), (0.0, 1.0), (1.0, 1.0), ("a",), (float("nan"),), (5.0,), None):
        with pytest.raises(ValueError, match="rates"):
            TrackerConfig(rates=bad)
    cfg = TrackerConfig(rates=[0.8, 1.2])
    assert cfg.rates == (0.8, 1.2) and isinstance(cfg.rates, tuple)
    assert TrackerConfig(rates=1.1).rates == (1.1,)
    assert TrackerConfig().rates == (1.0,)
    hash(cfg)  # still a static jit argument
