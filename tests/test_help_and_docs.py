"""What a new user reads before and while trying polypod: a description and --help for
every command and option, the documents and every citation of them in the code, and what
the first commands say (a simulated run, a bad --set, doctor with no devices, the model's
speed, the contact map, the experiment tables and plots)."""
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_version_and_a_description_and_help_for_every_command_and_option(capsys):
    import argparse

    from polypod import __version__
    from polypod.cli import build_parser, main
    assert main(["--version"]) == 0 and capsys.readouterr().out.strip() == f"polypod {__version__}"
    missing = []

    def walk(parser, name):
        if not parser.description:
            missing.append(f"{name}: no description")
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for sub, p in a.choices.items():
                    walk(p, f"{name} {sub}")
            elif not a.help:
                missing.append(f"{name} {'/'.join(a.option_strings) or a.dest}: no help")
    walk(build_parser(), "polypod")
    assert not missing
    assert "firmware/CONVENTIONS.md" in build_parser()._subparsers._group_actions[0].choices["gait"].description


def test_the_conventions_document_has_every_section_the_sources_cite():
    doc = ROOT / "firmware" / "CONVENTIONS.md"
    sections = {line[3:].strip() for line in doc.read_text().splitlines() if line.startswith("## ")}
    cited = {}
    files = [ROOT / "README.md"] + [p for d in ("docs", "boards", "firmware", "hal", "sim_hal", "tools", "tests")
                                    for p in (ROOT / d).rglob("*") if p.suffix in (".py", ".toml", ".md")
                                    and p != Path(__file__)]
    for path in files:
        text = path.read_text()
        gone = "NOTES" + ".md"      # (spelt so as not to match itself)
        assert gone not in text, f"{path} points at {gone}, which the repository does not have"
        # `CONVENTIONS.md, "Gait"`, or after a markdown link: [...](../firmware/CONVENTIONS.md), "Gait"
        for m in re.finditer(r'CONVENTIONS\.md(?:`|\))?(?: beside this file)?,?\s\(?((?:"[^"\n]+"(?:, )?)+)', text):
            for name in re.findall(r'"([^"]+)"', m.group(1)):
                cited.setdefault(name, path)
    assert {"Gait", "Sign conventions", "Controller", "Model 1", "Model 2"} <= set(cited)
    for name, path in cited.items():
        assert any(s == name or s.startswith(name + ":") for s in sections), f"{path} cites {name!r}"


def _headings(path: Path) -> set[str]:
    return {line.lstrip("#").strip() for line in path.read_text().splitlines() if line.startswith("#")}


def test_every_link_and_docs_citation_points_inside_the_repository():
    pages = [ROOT / "README.md", ROOT / "ARCHITECTURE.md", *sorted((ROOT / "docs").glob("*.md"))]
    for page in pages:
        text = page.read_text()
        for target, anchor in re.findall(r"\]\(([^)#\s]*)(?:#([^)\s]*))?\)", text):
            if "://" in target:
                continue
            linked = page.parent / target if target else page
            assert linked.exists(), f"{page.name} links to {target}, which is not in the repository"
            if anchor and linked.suffix == ".md":      # GitHub's heading anchors
                slugs = {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in _headings(linked)}
                assert anchor in slugs, f"{page.name} links to {target}#{anchor}, a heading {linked.name} lacks"
    outside = ("/work" + "/", "../" + "shared", "shared/" + "hardware")     # (spelt so as not to match itself)
    files = pages + [p for d in ("boards", "firmware", "hal", "sim_hal", "tools", "tests") for p in (ROOT / d).rglob("*")
                     if p.suffix in (".py", ".toml", ".md", ".sh", ".html") and p != Path(__file__)]
    for path in files:
        text = path.read_text()
        assert not any(o in text for o in outside), f"{path} names a path outside the repository"
        for name in re.findall(r"(?<![\w/.])docs/([\w.-]+)", text):     # not a URL's /docs/
            assert (ROOT / "docs" / name.rstrip(".")).exists(), f"{path} cites docs/{name}, which is not there"
        for name, section in re.findall(r'(?<![\w/.])docs/([\w-]+\.md)`?,? "([^"\n]+)"', text):
            assert section in _headings(ROOT / "docs" / name), f"{path} cites {name}, \"{section}\": no such section"


@pytest.mark.slow
def test_a_simulated_run_says_what_it_walks_on_in_m_s_too_and_where_its_telemetry_went(tmp_path, capsys):
    from polypod import boards
    from polypod.cli import main
    tel = tmp_path / "run.jsonl"
    assert main(["run", "--cycles", "1", "--telemetry", str(tel)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == ("run: centipede12 in the kinematic simulator on rugose:0.32 (the default; --terrain "
                        "flat|rugose:RG|... to change), seed 0, controller feedback, 1 cycle")
    assert ", A_v 0.0 deg -> " in lines[1] and " deg, displacement " in lines[1]
    summary = next(line for line in lines if line.startswith("summary:"))
    assert summary.startswith("summary: 1 cycle, mean speed ")
    from polypod.firmware.telemetry import read_telemetry
    blc = read_telemetry(str(tel))[2]["speed_blc_mean"]
    b = boards.load_board("centipede12")             # 6 modules of 0.12 m over a 6 s period
    assert b.body_length_m == pytest.approx(0.72) and b.gait.period_s == 6
    assert f"{blc:.3f} BLC = {blc * 0.72 / 6:.4f} m/s ({blc * 0.72:.3f} m a 6 s cycle)" in summary
    assert lines[-2] == f"telemetry: 1 cycle record and the summary written to {tel}"   # the summary last
    assert main(["run", "--cycles", "1", "--terrain", "flat"]) == 0
    assert capsys.readouterr().out.splitlines()[0].startswith("run: centipede12 in the kinematic simulator on flat, ")


@pytest.mark.slow
def test_set_errors_name_set_and_telemetry_names_a_shipped_board_by_name_and_hash(tmp_path, capsys):
    from polypod import boards
    from polypod.cli import main
    from polypod.firmware.telemetry import read_telemetry
    assert main(["run", "--set", "gait.period_s=-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("polypod: error: --set gait.period_s=-1: gait.period_s: -1 is not allowed"), err
    assert "centipede12.toml" not in err
    assert main(["run", "--set", "nosuch.key=1"]) == 2
    assert capsys.readouterr().err.startswith("polypod: error: --set nosuch.key=1: nosuch: unknown section")
    tel = tmp_path / "run.jsonl"
    assert main(["run", "--cycles", "1", "--terrain", "flat", "--telemetry", str(tel)]) == 0
    header = read_telemetry(str(tel))[0]
    shipped = boards.load_board("centipede12")
    assert header["board"] == "centipede12" and header["board_path"] is None
    assert header["board_sha256"] == shipped.board_sha256 and len(header["board_sha256"]) == 16
    mine = tmp_path / "mine.toml"
    assert main(["board", "copy", "centipede12", str(mine)]) == 0
    assert main(["run", "--board", str(mine), "--cycles", "1", "--terrain", "flat", "--telemetry", str(tel)]) == 2
    assert "is there already: give another path, or --force to replace it" in capsys.readouterr().err
    assert main(["run", "--board", str(mine), "--cycles", "1", "--terrain", "flat", "--telemetry", str(tel),
                 "--force"]) == 0
    header = read_telemetry(str(tel))[0]
    assert header["board_path"] == str(mine) and header["board_sha256"] == shipped.board_sha256   # same content


def test_with_no_devices_doctor_names_the_checks_it_skipped_and_check_says_the_cause_once(tmp_path, capsys):
    from polypod.cli import main
    from polypod.emulators import board_file
    missing = tmp_path / "ttyUSB9"
    path = board_file(tmp_path, str(missing), edit=lambda t: t.replace("i2c_bus = 1", f'i2c_bus = "{tmp_path}/i2c-9"'))
    assert main(["doctor", "--board", str(path)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert f"skip  the 24 servos of bus dxl (answer, model, errors, voltage): not checked, {missing} cannot be " \
           "opened" in out
    assert f"skip  the 1 MPR121 chip (answer, identity): not checked, no I2C bus {tmp_path}/i2c-9" in out
    assert out[-1] == "doctor: 3 problems, 2 checks skipped"      # device, bus, calibration file
    assert main(["calibrate", "check", "--once", "--board", str(path)]) == 1
    out = capsys.readouterr().out
    assert out.count(str(missing)) == 1 and "bus dxl not open, its 24 servos not read" in out
    assert "body_yaw_1" not in out                                  # no row per servo of a closed bus


def test_model_speed_says_why_its_v_open_is_faster_than_a_walk(capsys):
    from polypod.cli import main
    assert main(["model", "speed"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert "= 0.597 BLC (kinematic steady state: the no-slip speed of the ideal gait's geometry" in first
    assert "--v-open-blc takes a measured one" in first


@pytest.mark.slow
def test_the_contact_maps_ideal_stance_is_the_papers_pattern(tmp_path, capsys):
    from polypod import boards
    from polypod.cli import main
    from polypod.cli.plot import ideal_stance
    b = boards.load_board("centipede12")                 # N = 6, xi = 1, D = 0.5
    rows = ideal_stance(b, cycles=2, bins=48)
    # L1 stands while mod(tau_c, 2 pi) < pi, tau_c = tau_b - (1/6 + 1/2) pi: tau_b in [2 pi/3, 5 pi/3),
    # the bin centres (b + 0.5)/48 x 2 pi in it are bins 16..39; R1 half a cycle later
    assert rows[b.leg_names.index("L1")][:48] == [0] * 16 + [1] * 24 + [0] * 8
    assert rows[b.leg_names.index("R1")][:48] == [1] * 16 + [0] * 24 + [1] * 8
    # L2 lags by 2 pi xi / N: 8 bins later
    assert rows[b.leg_names.index("L2")][:48] == [1] * 0 + [0] * 24 + [1] * 24
    assert all(r[:48] == r[48:] for r in rows)
    tel = tmp_path / "run.jsonl"
    assert main(["run", "--cycles", "1", "--terrain", "flat", "--telemetry", str(tel)]) == 0
    capsys.readouterr()
    assert main(["plot", str(tel), "--out", str(tmp_path)]) == 0
    assert (tmp_path / "contact_map.png").read_bytes()[:4] == b"\x89PNG"


def test_experiment_tables_give_gains_in_per_cent_and_no_nan():
    from polypod.lab.experiments import format_table
    rows = [{"a_v_deg": 0, "speed_blc_mean": 0.25, "gain": None},
            {"a_v_deg": 10, "speed_blc_mean": 0.30, "baseline": "x", "gain": 0.2, "std_ratio": float("nan")}]
    lines = format_table(rows).splitlines()
    assert lines[0].split() == ["a_v_deg", "speed_blc_mean", "gain_pct", "std_ratio"]
    assert lines[1].split() == ["0", "0.250", "-", "-"]
    assert lines[2].split() == ["10", "0.300", "+20", "%", "-"]


@pytest.mark.slow
def test_the_sweep_plot_has_labelled_axes_says_sd_keeps_its_legend_off_the_data_and_shows_gamma(tmp_path,
                                                                                                  monkeypatch):
    import matplotlib.figure

    from polypod.lab.experiments import plot
    figures = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", lambda fig, *a, **k: figures.append(fig))
    rows = [{"legs": legs, "terrain": "rugose:0.32", "controller": f"open:{a}", "a_v_deg": a, "trials": 3,
             "speed_blc_mean": 0.2 + a / 1000, "speed_blc_std": 0.01, "gamma_mean": 0.8 - a / 100, "gamma_std": 0.02}
            for legs in (8, 12) for a in (0, 10, 20)]
    plot(rows, "av-sweep", str(tmp_path / "x.png"))
    [fig] = figures
    speed, gamma = fig.axes
    assert speed.get_xlabel() == gamma.get_xlabel() == "vertical amplitude A_v (deg)"
    assert speed.get_ylabel() == "speed (body lengths a cycle)" and gamma.get_ylabel() == "contact ratio gamma"
    assert "3 trials" in fig._suptitle.get_text() and "standard deviation (SD)" in fig._suptitle.get_text()
    legend = gamma.get_legend()
    assert legend is not None and len(legend.get_texts()) == 2
    fig.canvas.draw()
    assert legend.get_window_extent().x0 >= gamma.get_window_extent().x1      # beside the axes, not on the points
