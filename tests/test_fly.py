"""`fly` console script: the expert flies a sampled layout headless."""

from __future__ import annotations

import subprocess

from conftest import executable, ros_env

from drone_sim.fly import main


def test_fly_reports_a_successful_flight(capsys):
    assert main(['--seed', '3']) == 0
    out = capsys.readouterr().out
    assert 'event: goal' in out
    assert 'layout: goal (' in out and 'steps: ' in out and 'path length: ' in out


def test_fly_dynamic_with_gusts(capsys):
    assert main(['--seed', '4', '--mode', 'dynamic', '--gusts', '0.1']) == 0
    assert 'event: goal' in capsys.readouterr().out


def test_fly_is_seeded(capsys):
    main(['--seed', '5'])
    a = capsys.readouterr().out
    main(['--seed', '5'])
    assert capsys.readouterr().out == a
    main(['--seed', '6'])
    assert capsys.readouterr().out != a


def test_bad_arguments_get_one_clear_line(capsys):
    assert main(['--gusts', '2']) == 2
    err = capsys.readouterr().err
    assert err.strip().count('\n') == 0 and 'gust' in err and 'Traceback' not in err
    assert main(['--mode', 'warp']) == 2
    assert 'invalid choice' in capsys.readouterr().err
    assert main(['--start', '30', '4.5']) == 2
    err = capsys.readouterr().err
    assert 'outside the arena' in err and 'Traceback' not in err


def test_installed_console_script_runs():
    proc = subprocess.run([str(executable('drone_sim', 'fly')), '--seed', '2'], env=ros_env(),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert 'event: goal' in proc.stdout


def test_gui_without_a_display_is_a_clear_error(capsys, monkeypatch):
    monkeypatch.delenv('DISPLAY', raising=False)
    assert main(['--gui']) == 2
    assert 'needs a display' in capsys.readouterr().err


def test_bad_arguments_print_no_pybullet_banner():
    """The installed script checks its arguments before PyBullet loads: one stderr line only."""
    for args, line in [(['--gusts', '2'], 'fly: gust_prob must lie in [0, 1], got 2.0'),
                       (['--start', '30', '4.5'],
                        'fly: start (30.000, 4.500, 1.000) lies outside the arena')]:
        proc = subprocess.run([str(executable('drone_sim', 'fly')), *args], env=ros_env(),
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2
        assert proc.stderr.splitlines() == [line], proc.stderr
        assert proc.stdout == ''
