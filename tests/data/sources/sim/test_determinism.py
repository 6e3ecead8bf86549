from __future__ import annotations

import numpy as np

from bevtraj.data.sources.sim.cache import encode_scene
from bevtraj.data.sources.sim.scene import generate_scene


def test_same_seed_same_bytes(tiny_config) -> None:
    a = encode_scene(generate_scene(11, tiny_config), 0)
    b = encode_scene(generate_scene(11, tiny_config), 0)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        assert a[key].tobytes() == b[key].tobytes(), key
    c = encode_scene(generate_scene(12, tiny_config), 0)
    assert not np.array_equal(a["s0/bev"], c["s0/bev"]) or a["s0/positions"].shape != c["s0/positions"].shape


def test_roundabout_same_seed_same_bytes(tiny_config) -> None:
    cfg = tiny_config.with_updates(layouts=("roundabout",))
    a = encode_scene(generate_scene(5, cfg), 0)
    b = encode_scene(generate_scene(5, cfg), 0)
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].tobytes() == b[key].tobytes(), key
