"""The quality presets: one table, and a "paper" preset that is the paper's algorithm alone."""
import numpy as np
import pytest

from penumbra.core.settings import DEFAULT_QUALITY, PRESET_DESCRIPTIONS, QUALITY_PRESETS, Settings
from penumbra.pipeline.request import BakeRequest
from penumbra.ui.cli import build_parser


def test_paper_preset_is_the_papers_algorithm():
    # Fig. 7's tolerances (RSB eps, TDF nu, MF mu; paper Section 5) and none of
    # the repairs: no chord refinement, no validation/subdivision/fallback
    # (max_depth 0 returns before any of them), no accuracy trigger.
    s = Settings.preset("paper")
    assert (s.epsilon, s.nu, s.mu) == (0.05, 0.25, 0.333)
    assert s.chord_refinement == 0 and s.max_depth == 0 and s.subdivision_tolerance == 0.0
    assert s.mf_inner_ratio == 0.1  # "one order of magnitude more precise" (Section 3.3)


def test_standard_is_the_repaired_default():
    assert DEFAULT_QUALITY == "standard"
    s = Settings.preset("standard")
    # The paper's nu and mu; RSB five times as precise (core/settings.py says why).
    assert (s.epsilon, s.nu, s.mu, s.chord_refinement, s.max_depth) == (0.01, 0.25, 0.333, 2, 2)
    assert Settings() == s  # the field defaults are the default preset's
    assert BakeRequest().quality == "standard"
    from penumbra.api import BakeSettings
    assert BakeSettings().quality == "standard"


def test_presets_declared_once():
    assert QUALITY_PRESETS == ("draft", "paper", "standard", "high")
    assert set(PRESET_DESCRIPTIONS) == set(QUALITY_PRESETS)
    for name in QUALITY_PRESETS:
        Settings.preset(name)
    with pytest.raises(ValueError, match="draft, paper, standard, high"):
        Settings.preset("ultra")
    action = next(a for a in build_parser()._actions if a.dest == "quality")
    assert action.metavar == "draft|paper|standard|high"


def test_draft_is_the_papers_polygon_at_coarser_tolerances():
    # The draft preset is for layout checks: no repair layer at all (the
    # field defaults are the standard preset's, so it must say so itself).
    d = Settings.preset("draft")
    assert (d.chord_refinement, d.max_depth, d.subdivision_tolerance) == (0, 0, 0.0)
    assert d.epsilon > Settings.preset("paper").epsilon


@pytest.mark.parametrize("seed", [-1, 2 ** 64, 1.5])
def test_a_seed_outside_64_bits_is_refused_with_a_message(seed):
    with pytest.raises(ValueError, match="seed must be an integer from 0 to 2\\*\\*64 - 1"):
        Settings(seed=seed)


def test_the_largest_seeds_bake():
    from penumbra.core import rng

    assert rng.uniform(2 ** 64 - 1, np.arange(3), 1, 2).shape == (3,)
    assert not np.array_equal(rng.uniform(2 ** 63, np.arange(3), 1), rng.uniform(2 ** 63 + 1, np.arange(3), 1))
