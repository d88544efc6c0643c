"""config_hash names a run's numbers: equal configs hash alike wherever the results live,
and a value that changes the numbers changes the hash."""

from __future__ import annotations

from ackermann.cli.runner import compose
from ackermann.conf.values import config_hash, portable_path


def test_the_results_root_is_no_part_of_the_hash(monkeypatch):
    for residual in ("off", "on"):
        cfg = compose("simulate", [f"residual={residual}"])
        monkeypatch.setenv("ACKERMANN_RESULTS", "/laptop/results")
        laptop = config_hash(cfg)
        monkeypatch.setenv("ACKERMANN_RESULTS", "/cluster/scratch/me/results/")
        assert config_hash(cfg) == laptop, residual
        monkeypatch.delenv("ACKERMANN_RESULTS")
        assert config_hash(cfg) == laptop, residual


def test_the_network_used_and_the_numbers_change_the_hash():
    base = config_hash(compose("simulate", ["residual=on"]))
    other = compose("simulate", ["residual=on", "residual.path=/elsewhere/net.pt"])
    assert config_hash(other) != base
    # with no network used its path is no part of the numbers
    off = config_hash(compose("simulate", []))
    assert config_hash(compose("simulate", ["residual.path=/elsewhere/net.pt"])) == off
    assert (
        config_hash(compose("simulate", ["controller.params.gain=2", "controller=stanley"])) != off
    )


def test_a_path_names_alike_however_the_root_is_spelled(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    cfg = compose("simulate", ["residual=on", "residual.path=results/residual/x.pt"])
    monkeypatch.delenv("ACKERMANN_RESULTS", raising=False)
    relative = config_hash(cfg)
    monkeypatch.setenv("ACKERMANN_RESULTS", str(tmp_path / "results"))
    assert config_hash(cfg) == relative
    monkeypatch.setenv("ACKERMANN_RESULTS", "./results/")
    assert config_hash(cfg) == relative


def test_a_path_is_portable_only_under_the_results_root(monkeypatch):
    monkeypatch.setenv("ACKERMANN_RESULTS", "/data/results")
    assert portable_path("/data/results/residual/a.pt") == "${results}/residual/a.pt"
    assert portable_path("/data/results-old/a.pt") == "/data/results-old/a.pt"
    assert portable_path("/elsewhere/a.pt") == "/elsewhere/a.pt"
