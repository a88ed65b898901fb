"""Tests of the ``cstrctl`` command: --help, --version and the ``data`` subcommand."""

import os
import subprocess
import sys

import numpy as np
import pytest

import cstrctl
from cstrctl.cli import main
from cstrctl.data import IdentificationConfig, IODataset, generate_identification_data


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "cstrctl.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_help():
    result = run_cli("--help")
    assert result.returncode == 0
    assert "usage: cstrctl" in result.stdout
    assert "data" in result.stdout


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"cstrctl {cstrctl.__version__}"


def test_data_help(capsys):
    with pytest.raises(SystemExit) as info:
        main(["data", "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for option in ("--samples", "--seed", "--out", "--excitation", "--noise", "--limit-output"):
        assert option in out


def test_data_subprocess_writes_loadable_file(tmp_path):
    out = tmp_path / "data.npz"
    result = run_cli("data", "--samples", "500", "--seed", "1", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert str(out) in result.stdout
    assert "500 samples" in result.stdout
    ds = IODataset.load(out)
    assert ds.n_samples == 500 and ds.dt == 0.2
    assert sorted(os.listdir(tmp_path)) == ["data.npz"]
    # and a bad value: non-zero exit, the argument named, no traceback
    result = run_cli("data", "--samples", "0", "--out", str(tmp_path / "bad.npz"))
    assert result.returncode != 0
    assert "n_samples" in result.stderr and "Traceback" not in result.stderr


def test_data_equals_library_call(tmp_path, capsys):
    out = tmp_path / "d.npz"
    assert main(["data", "--samples", "500", "--seed", "1", "--out", str(out)]) == 0
    assert str(out) in capsys.readouterr().out
    loaded = IODataset.load(out)
    direct = generate_identification_data(IdentificationConfig(n_samples=500, seed=1))
    for name in ("u", "y", "x"):
        assert getattr(loaded, name).tobytes() == getattr(direct, name).tobytes()
    assert loaded.metadata == direct.metadata


def test_data_options(tmp_path, capsys):
    out = tmp_path / "d.npz"
    assert main(["data", "--samples", "3000", "--seed", "2", "--excitation", "aprbs",
                 "--noise", "0.01", "--limit-output", "20", "23", "--out", str(out)]) == 0
    ds = IODataset.load(out)
    config = ds.metadata["config"]
    assert config["excitation"] == "aprbs" and config["noise_std"] == 0.01
    assert config["output_limits"] == [20.0, 23.0] and config["seed"] == 2
    assert ds.n_samples == 3000
    assert f"{len(ds.segment_starts)} segment(s)" in capsys.readouterr().out


def test_default_seed_is_zero(tmp_path):
    out = tmp_path / "d.npz"
    assert main(["data", "--samples", "50", "--out", str(out)]) == 0
    assert IODataset.load(out).metadata["config"]["seed"] == 0


def test_no_command_prints_help(capsys):
    assert main([]) != 0
    assert "usage: cstrctl" in capsys.readouterr().out


# argparse errors: exit status 2 with the option named in the message
PARSE_ERRORS = [
    (["data", "--samples", "abc", "--out", "x.npz"], "--samples"),
    (["data", "--samples", "1.5", "--out", "x.npz"], "--samples"),
    (["data", "--seed", "x", "--out", "x.npz"], "--seed"),
    (["data", "--noise", "loud", "--out", "x.npz"], "--noise"),
    (["data", "--excitation", "chirp", "--out", "x.npz"], "--excitation"),
    (["data", "--limit-output", "20", "--out", "x.npz"], "--limit-output"),
    (["data", "--samples", "10"], "--out"),
    (["data", "--sample", "10", "--out", "x.npz", "--bogus"], "--bogus"),
    (["nosuchcommand"], "nosuchcommand"),
]


@pytest.mark.parametrize(("argv", "match"), PARSE_ERRORS)
def test_parse_errors(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code != 0
    assert match in capsys.readouterr().err
    assert os.listdir(tmp_path) == []


# values that parse but are invalid: a one-line error naming the argument, no traceback
VALUE_ERRORS = [
    (["--samples", "0"], "n_samples"),
    (["--samples", "-5"], "n_samples"),
    (["--seed", "-1"], "seed"),
    (["--noise", "-0.1"], "noise_std"),
    (["--noise", "nan"], "noise_std"),
    (["--limit-output", "23", "20"], "output_limits"),
    (["--limit-output", "22", "23"], "output_limits"),
]


@pytest.mark.parametrize(("extra", "match"), VALUE_ERRORS)
def test_value_errors(extra, match, capsys, tmp_path):
    out = tmp_path / "d.npz"
    assert main(["data", "--samples", "50", *extra, "--out", str(out)]) != 0
    err = capsys.readouterr().err
    assert err.startswith("cstrctl data: error:")
    assert match in err
    assert not out.exists()


@pytest.mark.parametrize("where", ["missing folder", "a folder"])
def test_bad_output_path(where, tmp_path, capsys):
    target = tmp_path / "no" / "such" / "d.npz" if where == "missing folder" else tmp_path
    assert main(["data", "--samples", "50", "--out", str(target)]) != 0
    assert "cstrctl data: error:" in capsys.readouterr().err
    # nothing left behind, not even a temp file
    assert os.listdir(tmp_path) == []


def test_overwrites_existing_output(tmp_path):
    out = tmp_path / "d.npz"
    out.write_bytes(b"old")
    assert main(["data", "--samples", "40", "--out", str(out)]) == 0
    assert IODataset.load(out).n_samples == 40
    np.testing.assert_array_equal(IODataset.load(out).x[0], cstrctl.CSTR().steady_states(1)[0].x)
