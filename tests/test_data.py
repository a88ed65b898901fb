"""Tests of cstrctl.data: datasets, splits, noise, output limiting, safe and atomic save/load."""

import dataclasses
import glob
import json
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from cstrctl.data import (
    IdentificationConfig,
    IODataset,
    atomic_write,
    generate_identification_data,
    stale_temporaries,
)
from cstrctl.plant import CSTR, CSTRParams

DT = 0.2
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def standard():
    """The standard test record of the project."""
    return generate_identification_data(IdentificationConfig(n_samples=2000, seed=1))


@pytest.fixture(scope="module")
def limited():
    config = IdentificationConfig(n_samples=8000, seed=0, output_limits=(20.0, 23.0))
    return config, generate_identification_data(config)


def small_dataset(n=20, **kwargs):
    rng = np.random.default_rng(0)
    return IODataset(u=rng.uniform(0, 4, n), y=rng.normal(21, 1, n), dt=DT, **kwargs)


def runs(signal):
    change = np.flatnonzero(np.diff(signal)) + 1
    bounds = np.concatenate([[0], change, [signal.size]])
    return signal[bounds[:-1]], np.diff(bounds)


# --------------------------------------------------------------------------- the dataset
class TestIODataset:
    def test_columns_and_readonly(self):
        ds = IODataset(u=[1.0, 2.0, 3.0], y=[[4.0], [5.0], [6.0]], dt=0.5)
        assert ds.u.shape == (3, 1) and ds.y.shape == (3, 1)
        assert ds.n_samples == 3
        np.testing.assert_array_equal(ds.t, [0.0, 0.5, 1.0])
        assert ds.x is None and ds.segment_starts == (0,) and ds.metadata == {}
        with pytest.raises(ValueError, match="read-only"):
            ds.u[0, 0] = 9.0
        with pytest.raises(dataclasses.FrozenInstanceError):
            ds.dt = 1.0
        assert "n_samples=3" in repr(ds)

    def test_inputs_are_copied(self):
        u = np.ones(5)
        ds = IODataset(u=u, y=np.zeros(5), dt=DT)
        u[0] = 7.0
        assert ds.u[0, 0] == 1.0

    def test_metadata_normalised_to_json(self):
        ds = small_dataset(metadata={"limits": (20, 23), "nested": {"a": [1, 2]}})
        assert ds.metadata == {"limits": [20, 23], "nested": {"a": [1, 2]}}

    def test_segments_cover_the_record(self):
        ds = small_dataset(20, segment_starts=(0, 5, 12))
        parts = ds.segments()
        assert [p.n_samples for p in parts] == [5, 7, 8]
        np.testing.assert_array_equal(np.concatenate([p.u for p in parts]), ds.u)
        assert all(p.segment_starts == (0,) for p in parts)


class TestSplit:
    @pytest.mark.parametrize("n", [4, 10, 101, 2000])
    def test_time_order_and_last_quarter_as_one_block(self, n):
        ds = small_dataset(n, x=np.arange(2.0 * n).reshape(n, 2))
        train, val = ds.split()
        assert val.n_samples == round(0.25 * n)
        assert train.n_samples + val.n_samples == n
        for name in ("u", "y", "x"):
            np.testing.assert_array_equal(
                np.concatenate([getattr(train, name), getattr(val, name)]), getattr(ds, name))
        assert train.dt == val.dt == ds.dt
        assert train.metadata == val.metadata == ds.metadata

    def test_standard_record(self, standard):
        train, val = standard.split(validation_fraction=0.25)
        assert (train.n_samples, val.n_samples) == (1500, 500)
        np.testing.assert_array_equal(val.y, standard.y[1500:])
        np.testing.assert_array_equal(train.y, standard.y[:1500])

    @pytest.mark.parametrize(("starts", "train_starts", "val_starts"), [
        ((0,), (0,), (0,)),
        ((0, 300, 700), (0, 300, 700), (0,)),
        ((0, 300, 800), (0, 300), (0, 50)),
        ((0, 750), (0,), (0,)),        # a segment starting exactly at the cut
        ((0, 749, 751), (0, 749), (0, 1)),
    ])
    def test_segment_starts(self, starts, train_starts, val_starts):
        ds = small_dataset(1000, segment_starts=starts)
        train, val = ds.split()
        assert train.segment_starts == train_starts
        assert val.segment_starts == val_starts

    def test_other_fraction(self):
        train, val = small_dataset(100).split(validation_fraction=0.1)
        assert (train.n_samples, val.n_samples) == (90, 10)

    @pytest.mark.parametrize("fraction", [0.0, 1.0, -0.25, 1.5, float("nan")])
    def test_bad_fraction(self, fraction):
        with pytest.raises(ValueError, match="`validation_fraction`"):
            small_dataset(100).split(validation_fraction=fraction)

    def test_too_short_to_split(self):
        with pytest.raises(ValueError, match="empty part"):
            small_dataset(1).split()


class TestNoise:
    def test_statistics_and_reproducibility(self):
        ds = IODataset(u=np.ones(40_000), y=np.full(40_000, 21.0), dt=DT,
                       x=np.tile([30.0, 21.0], (40_000, 1)))
        noisy = ds.with_noise(0.05, rng=3)
        e = noisy.y[:, 0] - 21.0
        # the sample std has a relative standard error 1/sqrt(2N) = 0.35 %: 5 sigma bound
        assert e.std() == pytest.approx(0.05, rel=0.018)
        assert abs(e.mean()) < 5 * 0.05 / np.sqrt(e.size)
        np.testing.assert_array_equal(noisy.u, ds.u)
        np.testing.assert_array_equal(noisy.x, ds.x)
        assert noisy.metadata["noise_std"] == 0.05
        assert ds.metadata == {}  # original untouched
        assert noisy.y.tobytes() == ds.with_noise(0.05, rng=3).y.tobytes()
        assert noisy.y.tobytes() == ds.with_noise(0.05, rng=np.random.default_rng(3)).y.tobytes()
        assert not np.array_equal(noisy.y, ds.with_noise(0.05, rng=4).y)

    def test_zero_noise_is_identity(self, standard):
        np.testing.assert_array_equal(standard.with_noise(0.0, rng=0).y, standard.y)

    @pytest.mark.parametrize(("std", "exc"), [(-0.1, ValueError), (float("nan"), ValueError),
                                              ("0.1", TypeError)])
    def test_bad_std(self, std, exc):
        with pytest.raises(exc, match="`std`"):
            small_dataset().with_noise(std, rng=0)

    def test_noise_in_config(self):
        clean = generate_identification_data(IdentificationConfig(n_samples=3000, seed=2))
        noisy = generate_identification_data(IdentificationConfig(n_samples=3000, seed=2,
                                                                  noise_std=0.1))
        np.testing.assert_array_equal(noisy.u, clean.u)
        np.testing.assert_array_equal(noisy.x, clean.x)
        e = noisy.y - clean.y
        assert e.std() == pytest.approx(0.1, rel=0.07)  # 5 sigma of 1/sqrt(6000)


# --------------------------------------------------------------------------- generation
class TestGenerate:
    def test_standard_record_shape_and_content(self, standard):
        assert standard.n_samples == 2000 and standard.dt == 0.2
        assert standard.u.shape == (2000, 1) and standard.x.shape == (2000, 2)
        np.testing.assert_array_equal(standard.y[:, 0], standard.x[:, 1])
        ss = CSTR().steady_states(1.0)[0]
        np.testing.assert_array_equal(standard.x[0], ss.x)
        assert standard.u.min() >= 0.0 and standard.u.max() <= 4.0
        _, lengths = runs(standard.u[:, 0])
        assert np.all((lengths[:-1] >= 25) & (lengths[:-1] <= 100))

    def test_reproducible_bit_for_bit(self, standard):
        again = generate_identification_data(IdentificationConfig(n_samples=2000, seed=1))
        for name in ("u", "y", "x"):
            assert getattr(again, name).tobytes() == getattr(standard, name).tobytes()
        assert again.metadata == standard.metadata
        other = generate_identification_data(IdentificationConfig(n_samples=2000, seed=2))
        assert not np.array_equal(other.u, standard.u)
        assert not np.array_equal(other.y, standard.y)

    def test_default_training_record_prefix_of_the_signal(self):
        cfg = IdentificationConfig(n_samples=300)
        ds = generate_identification_data(cfg)
        assert ds.metadata["config"]["seed"] == 0 and ds.n_samples == 300

    def test_matches_sample_by_sample_simulation(self):
        # MATLAB's way: the plant advanced one sample at a time with the state carried over
        ds = generate_identification_data(IdentificationConfig(n_samples=300, seed=5))
        plant = CSTR()
        x = ds.x[0].copy()
        for k in range(ds.n_samples - 1):
            x = plant.step(x, ds.u[k, 0], ds.dt)
            np.testing.assert_allclose(ds.x[k + 1], x, rtol=0, atol=1e-8)

    def test_metadata_regenerates_the_record(self, standard):
        config = dict(standard.metadata["config"])
        config["params"] = CSTRParams(**config["params"])
        again = generate_identification_data(IdentificationConfig(**config))
        assert again.y.tobytes() == standard.y.tobytes()
        assert standard.metadata["source"] == "cstrctl.generate_identification_data"
        assert "cstrctl_version" in standard.metadata

    @pytest.mark.parametrize("kind", ["aprbs", "prbs"])
    def test_other_excitations(self, kind):
        ds = generate_identification_data(IdentificationConfig(n_samples=1000, seed=1,
                                                               excitation=kind))
        assert ds.n_samples == 1000
        assert np.all(np.isfinite(ds.y))
        if kind == "prbs":
            assert set(np.unique(ds.u)) == {0.0, 4.0}
        assert ds.metadata["config"]["excitation"] == kind

    def test_custom_x0_and_range(self):
        cfg = IdentificationConfig(n_samples=500, x0=(50.0, 20.0), u_min=1.0, u_max=2.0)
        ds = generate_identification_data(cfg)
        np.testing.assert_array_equal(ds.x[0], [50.0, 20.0])
        assert ds.u.min() >= 1.0 and ds.u.max() <= 2.0

    def test_config_is_frozen_and_keyword_only(self):
        with pytest.raises(dataclasses.FrozenInstanceError):
            IdentificationConfig().seed = 3
        with pytest.raises(TypeError):
            IdentificationConfig(8000)


class TestOutputLimiting:
    def test_restarts_and_all_outputs_within_limits(self, limited):
        _, ds = limited
        assert ds.n_samples == 8000
        assert len(ds.segment_starts) > 1
        assert np.all((ds.y >= 20.0) & (ds.y <= 23.0))
        x0 = CSTR().steady_states(1.0)[0].x
        for start in ds.segment_starts:
            np.testing.assert_array_equal(ds.x[start], x0)

    def test_segments_are_the_signal_minus_the_dropped_samples(self, limited):
        # truth: rebuild the excitation stream from the seed, re-simulate every segment from
        # x0 and check that Cb leaves the band exactly n_drop samples after its last sample
        config, ds = limited
        rng = np.random.default_rng(config.seed)
        stream = np.concatenate([config.excitation_signal(config.n_samples, rng)
                                 for _ in range(3)])
        plant = CSTR()
        x0 = config.initial_state()
        low, high = config.output_limits
        pos = 0
        parts = ds.segments()
        for i, seg in enumerate(parts):
            n = seg.n_samples
            np.testing.assert_array_equal(seg.u[:, 0], stream[pos:pos + n])
            last = i == len(parts) - 1
            extra = 0 if last else config.n_drop + 1
            x = plant.simulate(x0, stream[pos:pos + n + extra], config.dt)[:-1]
            np.testing.assert_allclose(x[:n], seg.x, rtol=0, atol=1e-8)
            inside = (x[:, 1] >= low) & (x[:, 1] <= high)
            assert inside[:n + config.n_drop].all() if not last else inside.all()
            if not last:
                assert not inside[n + config.n_drop]
            pos += n + extra

    def test_restarts_do_not_resimulate_the_whole_rest(self, monkeypatch):
        # each restart used to simulate the whole remaining record (quadratic: 128 restarts
        # on 2000 samples simulated ~130 000 samples); now about what is kept and dropped
        simulated = []
        real = CSTR.simulate

        def counting(self, x0, u, dt, **kwargs):
            simulated.append(len(u))
            return real(self, x0, u, dt, **kwargs)

        monkeypatch.setattr(CSTR, "simulate", counting)
        ds = generate_identification_data(IdentificationConfig(n_samples=2000, seed=0,
                                                               output_limits=(21.0, 22.0)))
        n_restarts = len(ds.segment_starts)
        assert n_restarts > 50
        assert ds.n_samples == 2000 and np.all((ds.y >= 21.0) & (ds.y <= 22.0))
        assert sum(simulated) < 2000 + 100 * n_restarts

    def test_no_restart_with_wide_limits(self):
        ds = generate_identification_data(IdentificationConfig(n_samples=1000, seed=1,
                                                               output_limits=(0.0, 25.0)))
        plain = generate_identification_data(IdentificationConfig(n_samples=1000, seed=1))
        assert ds.segment_starts == (0,)
        np.testing.assert_array_equal(ds.y, plain.y)

    def test_initial_state_outside_limits(self):
        cfg = IdentificationConfig(n_samples=100, output_limits=(22.0, 23.0))
        with pytest.raises(ValueError, match="outside output_limits"):
            generate_identification_data(cfg)

    def test_limits_too_tight(self):
        cfg = IdentificationConfig(n_samples=50, output_limits=(21.47, 21.48), n_drop=5)
        with pytest.raises(ValueError, match="too tight"):
            generate_identification_data(cfg)

    def test_split_of_limited_record(self, limited):
        _, ds = limited
        train, val = ds.split()
        cut = train.n_samples
        assert train.segment_starts == tuple(s for s in ds.segment_starts if s < cut)
        assert val.segment_starts == (0, *(s - cut for s in ds.segment_starts if s > cut))
        for part in (train, val):
            for start in part.segment_starts[1:]:
                np.testing.assert_array_equal(part.x[start], ds.x[0])


# --------------------------------------------------------------------------- save / load
def assert_same_dataset(a, b):
    for name in ("u", "y"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
        assert getattr(a, name).dtype == getattr(b, name).dtype == np.float64
    assert (a.x is None) == (b.x is None)
    if a.x is not None:
        assert a.x.tobytes() == b.x.tobytes()
    assert a.dt == b.dt
    assert a.segment_starts == b.segment_starts
    assert a.metadata == b.metadata


class TestSaveLoad:
    def test_round_trip_exact(self, tmp_path, standard):
        path = tmp_path / "standard.npz"
        standard.save(path)
        assert_same_dataset(IODataset.load(path), standard)
        assert_same_dataset(IODataset.load(str(path)), standard)

    def test_round_trip_without_states_and_with_segments(self, tmp_path, limited):
        _, ds = limited
        ds.save(tmp_path / "limited.npz")
        assert_same_dataset(IODataset.load(tmp_path / "limited.npz"), ds)
        bare = small_dataset(13, segment_starts=(0, 4),
                             metadata={"note": "é ünïcode", "nan": float("nan") > 0})
        bare.save(tmp_path / "bare.npz")
        assert_same_dataset(IODataset.load(tmp_path / "bare.npz"), bare)

    def test_round_trip_awkward_floats(self, tmp_path):
        y = np.array([0.1, 1e-300, -0.0, 5e-324, 1.7976931348623157e308, 21.476383293937959])
        ds = IODataset(u=np.arange(6.0), y=y, dt=0.1 + 0.2)
        ds.save(tmp_path / "f.npz")
        assert_same_dataset(IODataset.load(tmp_path / "f.npz"), ds)

    def test_no_pickle_in_file(self, tmp_path, standard):
        standard.save(tmp_path / "s.npz")
        with np.load(tmp_path / "s.npz", allow_pickle=False) as npz:
            assert set(npz.files) == {"u", "y", "x", "header"}
            header = json.loads(str(npz["header"]))
        assert header["format"] == "cstrctl.IODataset" and header["format_version"] == 1

    def test_file_mode_like_a_plain_open(self, tmp_path, standard):
        standard.save(tmp_path / "mine.npz")
        with open(tmp_path / "plain", "wb"):
            pass
        mode = os.stat(tmp_path / "mine.npz").st_mode & 0o777
        assert mode == os.stat(tmp_path / "plain").st_mode & 0o777

    def test_overwrite(self, tmp_path):
        path = tmp_path / "d.npz"
        small_dataset(10).save(path)
        new = small_dataset(30)
        new.save(path)
        assert IODataset.load(path).n_samples == 30
        assert sorted(os.listdir(tmp_path)) == ["d.npz"]

    def test_missing_file(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            IODataset.load(tmp_path / "nope.npz")

    def test_missing_folder_on_save(self, tmp_path):
        with pytest.raises(FileNotFoundError):
            small_dataset().save(tmp_path / "no" / "such" / "d.npz")


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data(), n=st.integers(1, 60), dt=st.floats(1e-6, 1e3),
       with_x=st.booleans(), metadata=st.dictionaries(
           st.text(max_size=8), st.one_of(st.integers(-10**6, 10**6), st.text(max_size=8),
                                          st.lists(st.booleans(), max_size=3)), max_size=4))
def test_save_load_round_trip_property(tmp_path, data, n, dt, with_x, metadata):
    u = data.draw(hnp.arrays(np.float64, n, elements=finite))
    y = data.draw(hnp.arrays(np.float64, (n, 1), elements=finite))
    x = data.draw(hnp.arrays(np.float64, (n, 2), elements=finite)) if with_x else None
    starts = sorted(data.draw(st.sets(st.integers(1, max(n - 1, 1)), max_size=4)))
    starts = tuple(s for s in [0, *starts] if s < n)
    ds = IODataset(u=u, y=y, dt=dt, x=x, segment_starts=starts, metadata=metadata)
    path = tmp_path / "prop.npz"
    ds.save(path)
    assert_same_dataset(IODataset.load(path), ds)
    if round(0.25 * n) >= 1:  # n >= 3
        train, val = ds.split()
        np.testing.assert_array_equal(np.concatenate([train.u, val.u]), ds.u)
        assert val.n_samples == round(0.25 * n)


# ------------------------------------------------------------------ atomic writes
TEXT = {"encoding": "utf-8", "newline": ""}


@pytest.mark.parametrize("fsync", [False, True])
@pytest.mark.parametrize(("mode", "old", "new"), [("wb", b"old\x00bytes", b"new bytes"),
                                                   ("w", "old text\n", "new text\r\n")])
def test_atomic_write_replaces_the_file_whole_or_not_at_all(tmp_path, monkeypatch, fsync,
                                                            mode, old, new):
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: synced.append(fd) or real_fsync(fd))
    def read(path):
        with open(path, mode.replace("w", "r"), **({} if "b" in mode else TEXT)) as fh:
            return fh.read()

    for target in (tmp_path / "kept.bin", tmp_path / "absent.bin"):
        if target.name == "kept.bin":
            with atomic_write(target, mode, fsync=fsync) as fh:
                fh.write(old)
            assert read(target) == old
        with pytest.raises(RuntimeError, match="half way"), \
                atomic_write(target, mode, fsync=fsync) as fh:
            fh.write(new)
            fh.flush()  # on the disk, under its temporary name
            assert len(stale_temporaries(tmp_path, target.name)) == 1
            raise RuntimeError("half way")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.bin"]
    assert read(tmp_path / "kept.bin") == old
    assert len(synced) == (1 if fsync else 0)  # the one write that ended, synced on asking
    with atomic_write(tmp_path / "kept.bin", mode, fsync=fsync) as fh:
        fh.write(new)
    assert read(tmp_path / "kept.bin") == new and len(synced) == (2 if fsync else 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.bin"]


def test_a_killed_writer_leaves_the_old_file_and_a_temporary_that_is_found(tmp_path):
    target = tmp_path / "table.parquet"
    target.write_bytes(b"old")
    code = ("import os, sys\nfrom cstrctl.data import atomic_write\n"
            "with atomic_write(sys.argv[1], fsync=True) as fh:\n"
            "    fh.write(b'half')\n    fh.flush()\n    os._exit(9)  # no clean-up runs\n")
    done = subprocess.run([sys.executable, "-c", code, str(target)], check=False,
                          env={**os.environ, "PYTHONPATH": ROOT})
    assert done.returncode == 9
    assert target.read_bytes() == b"old"
    (left,) = stale_temporaries(tmp_path)
    assert stale_temporaries(tmp_path, "table.parquet") == [left]
    assert stale_temporaries(tmp_path, "other.parquet") == []
    assert open(left, "rb").read() == b"half"
    # hidden and not ending in the target's extension: a reader's pattern skips it
    assert glob.glob(os.path.join(tmp_path, "*.parquet")) == [str(target)]


def write_random_bytes(path):
    path.write_bytes(np.random.default_rng(0).bytes(4096))


def write_truncated(path):
    small_dataset(500).save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def write_empty(path):
    path.write_bytes(b"")


def write_foreign_npz(path):
    rng = np.random.default_rng(0)
    with open(path, "wb") as fh:
        np.savez(fh, a=rng.normal(size=10), b=rng.normal(size=(3, 3)))


def write_object_npz(path):
    with open(path, "wb") as fh:
        np.savez(fh, u=np.array([{"a": 1}, None], dtype=object), y=np.ones(2),
                 header=np.array([{"format": "cstrctl.IODataset"}], dtype=object))


def write_npy(path):
    with open(path, "wb") as fh:
        np.save(fh, np.ones(5))


def write_pickle(path):
    path.write_bytes(pickle.dumps({"u": [1.0], "y": [2.0]}))


def write_header(header, **arrays):
    def write(path):
        fields = {"u": np.ones(3), "y": np.ones(3), **arrays}
        with open(path, "wb") as fh:
            np.savez(fh, header=np.array(json.dumps(header)), **fields)
    return write


GOOD_HEADER = {"format": "cstrctl.IODataset", "format_version": 1, "dt": 0.2,
               "segment_starts": [0], "metadata": {}}

BAD_FILES = [
    ("random bytes", write_random_bytes, "not a readable cstrctl dataset"),
    ("truncated", write_truncated, "not a readable cstrctl dataset"),
    ("empty", write_empty, "not a readable cstrctl dataset"),
    ("foreign npz", write_foreign_npz, "not a readable cstrctl dataset"),
    ("object arrays", write_object_npz, "not a readable cstrctl dataset"),
    (".npy file", write_npy, "not a readable cstrctl dataset"),
    ("pickle", write_pickle, "not a readable cstrctl dataset"),
    ("header not JSON", lambda p: np.savez(p, header=np.array("{not json"), u=np.ones(2),
                                           y=np.ones(2)), "not a readable cstrctl dataset"),
    ("header a string", write_header("cstrctl.IODataset"), "not a cstrctl dataset file"),
    ("header a list", write_header([1, 2]), "not a cstrctl dataset file"),
    ("other format", write_header({**GOOD_HEADER, "format": "other"}),
     "not a cstrctl dataset file"),
    ("newer version", write_header({**GOOD_HEADER, "format_version": 2}),
     "format version 2"),
    ("no version", write_header({k: v for k, v in GOOD_HEADER.items()
                                 if k != "format_version"}), "format version None"),
    ("no dt", write_header({k: v for k, v in GOOD_HEADER.items() if k != "dt"}),
     "lacks the field 'dt'"),
    ("no y", lambda p: write_header(GOOD_HEADER)(p) or _drop_y(p), "lacks the field 'y'"),
    ("metadata a list", write_header({**GOOD_HEADER, "metadata": [1]}),
     "not a valid cstrctl dataset"),
    ("segment_starts an int", write_header({**GOOD_HEADER, "segment_starts": 0}),
     "not a valid cstrctl dataset"),
    ("fractional segment start", write_header({**GOOD_HEADER, "segment_starts": [0, 1.5]}),
     "not a valid cstrctl dataset"),
    ("u and y lengths", write_header(GOOD_HEADER, y=np.ones(4)), "same number of samples"),
    ("negative dt", write_header({**GOOD_HEADER, "dt": -1.0}), "`dt`"),
    ("NaN in y", write_header(GOOD_HEADER, y=np.array([1.0, np.nan, 2.0])),
     "`y` must be finite"),
]


def _drop_y(path):
    with np.load(path) as npz:
        fields = {k: npz[k] for k in npz.files if k != "y"}
    with open(path, "wb") as fh:
        np.savez(fh, **fields)


@pytest.mark.parametrize(("label", "write", "match"), BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_files_raise_clear_value_error(tmp_path, label, write, match):
    path = tmp_path / "bad.npz"
    write(path)
    with pytest.raises(ValueError, match=match):
        IODataset.load(path)


class TestAtomicSave:
    @pytest.mark.parametrize("error", [OSError("disk full"), KeyboardInterrupt()])
    def test_failure_leaves_nothing_behind(self, tmp_path, monkeypatch, error):
        def broken_savez(fh, **arrays):
            fh.write(b"PK\x03\x04 half a file")
            raise error

        monkeypatch.setattr(np, "savez", broken_savez)
        with pytest.raises(type(error)):
            small_dataset().save(tmp_path / "new.npz")
        assert os.listdir(tmp_path) == []

    def test_failure_keeps_existing_file_intact(self, tmp_path, monkeypatch, standard):
        path = tmp_path / "data.npz"
        standard.save(path)
        before = path.read_bytes()

        def broken_savez(fh, **arrays):
            fh.write(b"garbage")
            raise OSError("disk full")

        monkeypatch.setattr(np, "savez", broken_savez)
        with pytest.raises(OSError, match="disk full"):
            small_dataset().save(path)
        assert path.read_bytes() == before
        assert os.listdir(tmp_path) == ["data.npz"]
        monkeypatch.undo()
        assert_same_dataset(IODataset.load(path), standard)

    def test_failure_in_rename_cleans_up(self, tmp_path, monkeypatch):
        def broken_replace(src, dst):
            raise OSError("rename failed")

        monkeypatch.setattr(os, "replace", broken_replace)
        with pytest.raises(OSError, match="rename failed"):
            small_dataset().save(tmp_path / "new.npz")
        assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- bad inputs
NAN = float("nan")
DATASET_ERRORS = [
    (dict(u=np.ones(5), y=np.ones(4)), ValueError, "same number of samples"),
    (dict(u=np.ones((5, 2)), y=np.ones(5)), ValueError, r"`u` must have shape"),
    (dict(u=np.ones(5), y=np.ones((5, 3))), ValueError, r"`y` must have shape"),
    (dict(u=np.ones((5, 1, 1)), y=np.ones(5)), ValueError, r"`u` must have shape"),
    (dict(u=[], y=[]), ValueError, "at least one sample"),
    (dict(u=[1.0, NAN], y=[1.0, 2.0]), ValueError, "`u` must be finite"),
    (dict(u=[1.0, 2.0], y=[np.inf, 2.0]), ValueError, "`y` must be finite"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], dt=0.0), ValueError, "`dt`"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], dt=-0.2), ValueError, "`dt`"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], dt=NAN), ValueError, "`dt`"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], dt="0.2"), TypeError, "`dt`"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], x=np.ones((2, 3))), ValueError, "`x` must have shape"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], x=np.ones((3, 2))), ValueError, "`x` must have shape"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], x=[[1.0, NAN], [1.0, 1.0]]), ValueError,
     "`x` must be finite"),
    (dict(u=[1.0] * 5, y=[1.0] * 5, segment_starts=(1, 3)), ValueError, "`segment_starts`"),
    (dict(u=[1.0] * 5, y=[1.0] * 5, segment_starts=(0, 3, 2)), ValueError,
     "`segment_starts`"),
    (dict(u=[1.0] * 5, y=[1.0] * 5, segment_starts=(0, 3, 3)), ValueError,
     "`segment_starts`"),
    (dict(u=[1.0] * 5, y=[1.0] * 5, segment_starts=(0, 5)), ValueError, "`segment_starts`"),
    (dict(u=[1.0] * 5, y=[1.0] * 5, segment_starts=()), ValueError, "`segment_starts`"),
    (dict(u=[1.0] * 5, y=[1.0] * 5, segment_starts=(0, 2.7)), TypeError, "`segment_starts`"),
    (dict(u=[1.0] * 5, y=[1.0] * 5, segment_starts=0), TypeError, "`segment_starts`"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], metadata=[1]), TypeError, "`metadata` must be a dict"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], metadata={"a": object()}), TypeError,
     "`metadata` must be JSON"),
    (dict(u=[1.0, 2.0], y=[1.0, 2.0], Ts=0.2), TypeError, "Ts"),
]


@pytest.mark.parametrize(("kwargs", "exc", "match"), DATASET_ERRORS)
def test_dataset_errors(kwargs, exc, match):
    kwargs = {"dt": DT, **kwargs}
    with pytest.raises(exc, match=match):
        IODataset(**kwargs)


def test_dataset_is_keyword_only():
    with pytest.raises(TypeError):
        IODataset([1.0], [1.0], 0.2)


CONFIG_ERRORS = [
    (dict(n_samples=0), ValueError, "`n_samples`"),
    (dict(n_samples=100.0), TypeError, "`n_samples`"),
    (dict(n_samples=10_000_001), ValueError,
     r"`n_samples` must be an integer 1 <= n <= 10000000 \(larger values cannot run"),
    (dict(n_samples=10**12), ValueError, r"`n_samples` must be an integer 1 <= n <= 10000000"),
    (dict(dt=0.0), ValueError, "`dt`"),
    (dict(dt=-0.2), ValueError, "`dt`"),
    (dict(dt=NAN), ValueError, "`dt`"),
    (dict(excitation="chirp"), ValueError, "`excitation`"),
    (dict(u_min=3.0, u_max=1.0), ValueError, "`u_min` must be smaller than `u_max`"),
    (dict(u_min=2.0, u_max=2.0), ValueError, "`u_min` must be smaller than `u_max`"),
    (dict(u_max=NAN), ValueError, "`u_min` must be smaller than `u_max`"),
    (dict(u_max=5.0), ValueError, "plant's bounds"),
    (dict(u_min="0"), TypeError, "`u_min` must be a real number"),
    (dict(u_max=None), TypeError, "`u_max` must be a real number"),
    (dict(u_min=-1.0), ValueError, "plant's bounds"),
    (dict(hold_min=20.0, hold_max=5.0), ValueError, "`hold_min` must not exceed `hold_max`"),
    (dict(hold_min=0.0), ValueError, "`hold_min`"),
    (dict(hold_max=-5.0), ValueError, "`hold_max`"),
    (dict(x0=(30.0,)), ValueError, "`x0` must have shape"),
    (dict(x0=(30.0, 21.0, 1.0)), ValueError, "`x0` must have shape"),
    (dict(x0=(0.0, 21.0)), ValueError, "`x0` must have a positive level"),
    (dict(x0=(NAN, 21.0)), ValueError, "`x0` must be finite"),
    (dict(output_limits=(23.0, 20.0)), ValueError, "`output_limits`"),
    (dict(output_limits=(20.0, 20.0)), ValueError, "`output_limits`"),
    (dict(output_limits=(20.0,)), ValueError, "`output_limits` must have shape"),
    (dict(output_limits=(20.0, NAN)), ValueError, "`output_limits` must be finite"),
    (dict(n_drop=-1), ValueError, "`n_drop`"),
    (dict(n_drop=1.5), TypeError, "`n_drop`"),
    (dict(noise_std=-0.1), ValueError, "`noise_std`"),
    (dict(noise_std=NAN), ValueError, "`noise_std`"),
    (dict(seed=-1), ValueError, "`seed`"),
    (dict(seed=1.5), TypeError, "`seed`"),
    (dict(seed=np.random.default_rng(0)), TypeError, "`seed`"),
    (dict(params={"k1": 1.0}), TypeError, "`params`"),
    (dict(samples=100), TypeError, "samples"),
    (dict(Ts=0.2), TypeError, "Ts"),
]


@pytest.mark.parametrize(("kwargs", "exc", "match"), CONFIG_ERRORS)
def test_config_errors(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        IdentificationConfig(**kwargs)


def test_plot_draws_input_output_and_restarts():
    import matplotlib

    matplotlib.use("Agg")
    ds = IODataset(u=[1.0, 1.0, 2.0, 2.0], y=[0.0, 0.5, 0.7, 1.2], dt=0.2,
                   segment_starts=(0, 2))
    fig = ds.plot()
    top, bottom = fig.axes
    assert top.get_ylabel() == "input $w_1$ (l/s)"
    assert bottom.get_ylabel() == "output $C_b$ (mol/l)"
    assert bottom.get_xlabel() == "time (s)"
    assert len(top.lines) == len(bottom.lines) == 2  # the record and the restart
    assert ds.plot(ax=fig.axes) is fig


def test_config_accepts_the_largest_record():
    assert IdentificationConfig(n_samples=10_000_000).n_samples == 10_000_000


def test_generate_rejects_wrong_config_type():
    with pytest.raises(TypeError, match="`config`"):
        generate_identification_data({"n_samples": 10})
