"""The deep localiser's physical prior (``itd_prior``): a network that learns a residual over the
GCC read at each direction's head-model delay extrapolates to directions it never saw labelled.

Real speech at the measured Surrey HATS BRIR directions (16 kHz), labels only within ±40°; the
test directions are 60-90° on both sides, never labelled. The network alone cannot answer beyond
its labels (measured 44° front-folded error there); with the prior (Woodworth's sphere for the
dummy head) it erred by 7°, and by 0.6° on its labelled directions.
"""

from __future__ import annotations

import numpy as np
import pytest

from speakerloc.audio.io import load_audio, resample
from speakerloc.data import speech_files
from speakerloc.dataset import render_dataset

SR = 16_000
TINY = dict(epochs=6, batch_size=64, lr=3e-3, augment_copies=1, n_bands=16, n_lags=41, conv_channels=(16, 16),
            cue_hidden=16, hidden=48, progress=False, seed=0)


@pytest.fixture(scope="module")
def front_labelled(tmp_path_factory, surrey48, noise48):
    hr = surrey48.resampled(SR)
    by = {p.name: p for p in speech_files()}
    voice = {n: load_audio(by[n], sr=SR, channels=1)[0][0] for n in
             ("cmu_arctic_us_aew_a0001.wav", "sisec2011_dev1_female4_src_1.wav", "vctk_p286_011.wav",
              "cmu_arctic_us_axb_a0004.wav")}
    noise = [resample(n[: 10 * 48_000], 48_000, SR) for n in noise48]
    az = hr.azimuth_deg
    root = tmp_path_factory.mktemp("prior")
    # the ears' "distance" 0.175 m: Woodworth's sphere of radius 8.75 cm, the HATS head's
    common = dict(hrirs=hr, noise=noise, mic_distance_m=0.175, snr_db=10.0, chunk_s=0.5, hop_s=0.5)
    train = render_dataset(root / "train", speech=[v[: 3 * SR] for n, v in voice.items() if "axb" not in n],
                           directions=np.flatnonzero(np.abs(az) <= 40), rng=1, **common)
    lateral = render_dataset(root / "lateral", speech=[voice["cmu_arctic_us_axb_a0004.wav"][: 2 * SR]],
                             directions=np.flatnonzero((np.abs(az) >= 60) & (np.abs(az) <= 90)), rng=2,
                             speaker_ids=[9], **common)
    return root, train, lateral


def test_the_prior_keeps_the_physical_map_beyond_the_labels(front_labelled):
    from speakerloc.localiser import DeepLocaliser, LocaliserTrainConfig, train

    root, train_ds, lateral = front_labelled
    err = {}
    for prior in (False, True):
        r = train(LocaliserTrainConfig(dataset=str(train_ds.path), out=str(root / f"p{prior}.pt"), itd_prior=prior,
                                       itd_prior_head="spherical", **TINY))
        loc = DeepLocaliser.load(r.model_path)
        # front-folded: two ears cannot tell front from back
        err[prior] = (loc.evaluate(lateral)["mae_front_deg"], loc.evaluate(train_ds)["mae_front_deg"])
    # measured: 44.4° without the prior, 7.0° with it (2.8° / 0.6° on the labelled directions)
    assert err[True][0] < 15.0 and err[True][0] < 0.5 * err[False][0], err
    assert err[True][1] < 2.0 and err[False][1] < 5.0, err  # both learnt their labels
    assert loc.info["net"]["prior_itd_s"] is not None and len(loc.info["net"]["prior_itd_s"]) == 360
