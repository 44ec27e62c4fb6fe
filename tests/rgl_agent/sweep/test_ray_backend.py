"""init_ray's validation: a bad combination of arguments fails with one error before Ray starts.
Trials and evaluation chunks on a real local Ray instance are test_sweep.py's."""

from __future__ import annotations

import re

import pytest

pytest.importorskip("ray", reason='the sweep tests need Ray: pip install "crowdnav-rgl[distributed]"')

from rgl_agent.sweep.ray_backend import init_ray  # noqa: E402


def test_num_cpus_with_an_address_raises_one_error_naming_it_before_ray_starts(monkeypatch):
    import ray

    def no_init(*a, **k):
        raise AssertionError("ray.init was called for num_cpus with an address")

    monkeypatch.setattr(ray, "init", no_init)
    with pytest.raises(ValueError, match="^" + re.escape("num_cpus applies to a local Ray instance only")):
        init_ray(address="auto", num_cpus=2)
