"""Windows of one sensor frame share its BEV work: ``Batch.frame_index`` / ``select`` and a forward
(and backward) that equals encoding every window's map on its own."""

from __future__ import annotations

import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_bevtraj import make_batch, tiny

from bevtraj.model.bevtraj import BEVTraj


def _shared_batch() -> tuple[object, object]:
    """Two identical batches of 4 windows over 2 frames; only the first carries the frame metadata."""
    plain = make_batch(b=4, n=4, seed=1)
    for i in (1, 3):  # windows 0, 1, 3 see the same frame
        plain.bev_features[i] = plain.bev_features[0]
    shared = make_batch(b=4, n=4, seed=1)
    shared.bev_features = plain.bev_features.clone()
    shared.scenes, shared.time_indices = ["s", "s", "q", "s"], [1, 1, 2, 1]
    return plain, shared


def test_frame_index_and_select() -> None:
    _, batch = _shared_batch()
    first, frames = batch.frame_index()  # type: ignore[attr-defined, misc]
    assert first.tolist() == [0, 2] and frames.tolist() == [0, 0, 1, 0]
    sub = batch.select(first)  # type: ignore[attr-defined]
    assert sub.batch_size == 2 and sub.scenes == ["s", "q"] and sub.time_indices == [1, 2]
    torch.testing.assert_close(sub.agents_past, batch.agents_past[[0, 2]])  # type: ignore[attr-defined]
    unique = make_batch(b=3)
    unique.scenes, unique.time_indices = ["a", "a", "b"], [1, 2, 1]
    assert unique.frame_index() is None  # every window has its own frame
    assert make_batch(b=3).frame_index() is None  # no metadata


def test_shared_frames_give_the_same_outputs_and_gradients() -> None:
    plain, shared = _shared_batch()
    torch.manual_seed(0)
    model = BEVTraj(tiny())
    outs = []
    for batch in (plain, shared):
        model.zero_grad()
        pred = model(batch)  # type: ignore[arg-type]
        model.loss(pred, batch)["total"].backward()  # type: ignore[arg-type]
        grads = {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}
        outs.append((pred, grads))
    (p_plain, g_plain), (p_shared, g_shared) = outs
    torch.testing.assert_close(p_shared.trajs, p_plain.trajs)
    torch.testing.assert_close(p_shared.probs, p_plain.probs)
    loc_plain, loc_shared = p_plain.aux.locations, p_shared.aux.locations
    assert loc_plain is not None and loc_shared is not None
    torch.testing.assert_close(loc_shared.encoder_bda[0], loc_plain.encoder_bda[0])
    assert g_plain.keys() == g_shared.keys()
    for name in g_plain:
        torch.testing.assert_close(g_shared[name], g_plain[name], rtol=1e-4, atol=1e-6, msg=name)


def test_the_sensor_encoder_runs_once_per_frame() -> None:
    _, batch = _shared_batch()
    seen: list[int] = []

    class Encoder(torch.nn.Module):
        out_channels = 4

        def forward(self, b: object) -> torch.Tensor:
            seen.append(b.batch_size)  # type: ignore[attr-defined]
            return b.bev_features  # type: ignore[attr-defined, no-any-return]

    model = BEVTraj(tiny(), sensor_encoder=Encoder())
    model(batch)  # type: ignore[arg-type]
    assert seen == [2]
