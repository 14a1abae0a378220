"""Contact patterns (paper Figs. 4-5): closed-form signals, then the command on a real run."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from spherical_joint_sim.analysis.patterns import SUSTAINED, contact_intervals, contact_pattern

PARAMS = {"ball.mass": 0.05, "joint.contact_stiffness": 5e5, "ball.link_stiffness": 1e4}


def test_contact_intervals():
    starts, ends = contact_intervals(np.array([1, 1, 0, 0, 1, 0, 1], dtype=bool))
    assert starts.tolist() == [0, 4, 6] and ends.tolist() == [2, 5, 7]


def test_bouncing_signal_closed_form():
    """U = delta + a sin(w t): one contact per period lasting half of it, so the contact frequency is
    w / 2 pi, the time in contact 1/2 and pi / duration = w."""
    dt, w, delta = 1e-5, 2000.0, 1e-3
    t = np.arange(200_000) * dt
    ball = np.zeros((t.size, 3))
    ball[:, 0] = delta + 1e-4 * np.sin(w * t + 0.1)
    cp = contact_pattern(t, ball, None, delta, PARAMS)
    assert cp.contacts_per_second[0] == pytest.approx(w / (2 * np.pi), rel=0.01)
    assert cp.contacts_per_second[1] <= cp.contacts_per_second[0] <= cp.contacts_per_second[2]
    assert cp.contact_fraction[0] == pytest.approx(0.5, abs=0.01)
    assert cp.contact_oscillation[0] == pytest.approx(w, rel=0.01)
    assert cp.sustained_contacts == 0                   # each contact is short: no asymptote
    assert cp.theory["sqrt(Ks/m)"] == pytest.approx(np.sqrt(1e4 / 0.05))


def test_free_flight_gives_the_link_frequency():
    """Never in contact: a damped free oscillation at w0; the free-flight fit returns w0."""
    dt, w0, zeta = 1e-5, 447.2, 0.02
    t = np.arange(50_000) * dt
    wd = w0 * np.sqrt(1 - zeta ** 2)
    ball = np.zeros((t.size, 3))
    ball[:, 0] = 1e-4 * np.exp(-zeta * w0 * t) * np.cos(wd * t)
    cp = contact_pattern(t, ball, np.zeros_like(ball), 1e-3, PARAMS)
    assert cp.contacts == 0 and cp.contact_fraction[0] == 0.0
    assert cp.link_oscillation == pytest.approx(w0, rel=1e-3)
    assert any("no contact" in n for n in cp.notes)


def test_a_long_contact_is_sustained():
    dt, delta = 1e-5, 1e-3
    t = np.arange(100_000) * dt
    u = delta + 1e-4 * np.sin(2000.0 * t)
    hold = (t > 0.40) & (t < 0.45)                       # 50 ms against the wall
    u[hold] = delta + 1e-5
    ball = np.zeros((t.size, 3))
    ball[:, 0] = u
    cp = contact_pattern(t, ball, None, delta, PARAMS)
    assert cp.sustained_threshold == pytest.approx(SUSTAINED * np.pi / np.sqrt((5e5 + 1e4) / 0.05))
    assert cp.sustained_contacts == 1
    assert cp.sustained_duration[0] == pytest.approx(0.05, rel=0.05)


@pytest.mark.slow
def test_patterns_command(tmp_path, default_params_file, subprocess_env):
    run = tmp_path / "run.mcap"
    subprocess.run([sys.executable, "-m", "spherical_joint_sim", "simulate", "--params", str(default_params_file),
                    "--duration", "0.2", "--out", str(run), "--set", "node.rate=20000"],
                   check=True, capture_output=True, env=subprocess_env, timeout=120)
    png = tmp_path / "fig4.png"
    cmd = [sys.executable, "-m", "spherical_joint_sim.cli.patterns"]
    out = subprocess.run([*cmd, str(run), "--plot", str(png)], capture_output=True, text=True,
                         env=subprocess_env, timeout=120)
    assert out.returncode == 0, out.stderr
    for text in ("contact frequency", "1 contact oscillation", "2 link oscillation", "3 contact frequency",
                 "4 contact asymptote", "sqrt(Ks/m) = 447.2"):
        assert text in out.stdout
    assert png.stat().st_size > 10000
    doc = json.loads(subprocess.run([*cmd, str(run), "--json"], capture_output=True, text=True,
                                    env=subprocess_env, timeout=120).stdout)
    assert doc["contacts"] > 10 and doc["link_oscillation"] == pytest.approx(447.2, rel=0.01)
    csv = tmp_path / "run.csv"
    subprocess.run([sys.executable, "-m", "spherical_joint_sim", "simulate", "--params", str(default_params_file),
                    "--duration", "0.1", "--out", str(csv)], check=True, capture_output=True,
                   env=subprocess_env, timeout=120)
    bad = subprocess.run([*cmd, str(csv)], capture_output=True, text=True, env=subprocess_env, timeout=60)
    assert bad.returncode == 2 and "--params" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    ok = subprocess.run([*cmd, str(csv), "--params", str(default_params_file), "--json"], capture_output=True,
                        text=True, env=subprocess_env, timeout=60)
    assert ok.returncode == 0 and json.loads(ok.stdout)["contacts"] > 0


# ---------------------------------------------------------------------------------------------
# sampling that resolves a contact: simulate and its plot warn when it does not
# ---------------------------------------------------------------------------------------------
def test_contact_sampling_counts_contacts_across_blocks():
    """Contacts of 3, 3, 7, 2 and 9 samples (median 3), cut into blocks at every possible place, also
    inside a contact and on its edges: the same median as the whole."""
    from spherical_joint_sim.analysis.patterns import ContactSampling
    inside = np.concatenate([[0], np.ones(3), [0, 0], np.ones(3), [0], np.ones(7), [0], np.ones(2), [0, 0],
                             np.ones(9)]).astype(bool)
    ball = np.zeros((inside.size, 3))
    ball[:, 0] = np.where(inside, 1.1e-3, 0.5e-3)
    for cuts in [(), (2,), (4, 5), (10, 11, 12, 13), tuple(range(1, inside.size))]:
        s = ContactSampling(1e-3, 1000.0)
        for part in np.split(np.arange(inside.size), cuts):
            s.add(ball[part], None)
        assert s.median == 3.0, cuts


def test_unresolved_contacts_names_a_rate_that_resolves_them():
    """A 1-sample contact at 1 kHz: the impact of the default scene lasts pi / sqrt((Kc + Ks)/m) =
    0.98 ms; the rate named gives it at least RESOLVED samples. Five samples need no note."""
    import re
    from spherical_joint_sim.analysis.patterns import RESOLVED, impact_duration, unresolved_contacts
    impact = np.pi / np.sqrt((5e5 + 1e4) / 0.05)
    assert impact_duration(PARAMS) == pytest.approx(impact)
    note = unresolved_contacts(1.0, 1000.0, PARAMS)
    rate = float(re.search(r"--set node.rate=(\d+)", note).group(1))
    assert rate * impact >= RESOLVED and rate == 10000.0
    assert unresolved_contacts(RESOLVED, 1000.0, PARAMS) is None


def test_link_oscillation_without_free_flight_is_said_not_nan():
    """Always in contact, no free flight to fit: '-' and a note, never 'nan'."""
    dt, delta = 1e-3, 1e-3
    t = np.arange(2000) * dt
    ball = np.zeros((t.size, 3))
    ball[:, 0] = delta + 1e-4 * (1.1 + np.sin(700.0 * t))
    cp = contact_pattern(t, ball, None, delta, PARAMS)
    assert not np.isfinite(cp.link_oscillation)
    assert "nan" not in cp.summary() and any("link oscillation not measured" in n for n in cp.notes)
