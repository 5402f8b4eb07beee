"""Shared clips: a held-out Groove performance through FluidSynth, made once per test session."""

from __future__ import annotations

import pytest

from tests.transcribe.groove import groove_clip, have_fluidsynth, render_clip

# the dataset's validation split; not tuned on
HELD_OUT = "gmd_drummer1_session2_142_gospel_120_beat_4-4.mid"


def _need_fluidsynth():
    if not have_fluidsynth():
        pytest.skip("needs fluidsynth and fluid-soundfont-gm (make setup installs them: "
                    ".ci/ensure-fluidsynth)")


@pytest.fixture(scope="session")
def gospel(tmp_path_factory):
    """(clip, wav): 20 s of the held-out gospel groove from 10 s, drums alone."""
    _need_fluidsynth()
    clip = groove_clip(HELD_OUT, 10.0, 20.0)
    return clip, render_clip(clip, tmp_path_factory.mktemp("groove"))


@pytest.fixture(scope="session")
def gospel_mixed(tmp_path_factory, gospel):
    """(clip, wav): the same with a Freedoom song's bass and chords under it (-6 dB)."""
    clip, _ = gospel
    return clip, render_clip(clip, tmp_path_factory.mktemp("groove_mixed"), "freedoom_d_read_m.mid")
