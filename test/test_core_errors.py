"""One error root: every error the project raises on purpose is a ``DovAlignError``, typed by kind,
with the underlying cause kept (``raise ... from exc``)."""

from __future__ import annotations

import pytest
import yaml

from dov_align_ros.core import errors
from dov_align_ros.core.config import AlignmentConfig
from dov_align_ros.core.errors import BagError, ConfigError, DovAlignError, UsageError


def test_every_error_has_the_one_root():
    kinds = [getattr(errors, n) for n in errors.__all__ if n != "DovAlignError"]
    assert len(kinds) >= 5
    for kind in kinds:
        assert issubclass(kind, DovAlignError), kind
    assert not issubclass(UsageError, BagError)  # a bad parameters file is not a bag problem
    assert issubclass(ConfigError, ValueError)


def test_bad_alignment_parameter_is_a_config_error():
    with pytest.raises(ConfigError, match="bogus"):
        AlignmentConfig.from_params({"bogus": 1.0})
    with pytest.raises(ConfigError, match="coarse_s"):
        AlignmentConfig.from_params({"coarse_s": -5.0})


def test_unreadable_parameters_file_is_a_usage_error_with_its_cause(tmp_path):
    from dov_align_ros.offline.replay import load_params_file

    bad = tmp_path / "p.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(UsageError) as info:
        load_params_file(bad)
    assert isinstance(info.value.__cause__, yaml.YAMLError)
    with pytest.raises(UsageError) as info:
        load_params_file(tmp_path / "missing.yaml")
    assert isinstance(info.value.__cause__, OSError)


@pytest.mark.parametrize("suffix", [".mcap", ".db3"])
def test_damaged_bag_is_a_bag_error_with_its_cause(tmp_path, suffix):
    from dov_align_ros.offline.reader import BagReader

    path = tmp_path / f"junk{suffix}"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 8 if suffix == ".mcap" else b"x" * 4096)
    with pytest.raises(BagError) as info:
        with BagReader(path) as bag:
            for _ in bag.messages(bag.topics()):
                pass
    assert info.value.__cause__ is not None
    with pytest.raises(BagError) as info:
        with BagReader(path) as bag:
            for _ in bag.batches(bag.topics(), 100):
                pass
    assert info.value.__cause__ is not None
