"""No output option writes inside the installed package (issue 19, item 8): the shipped
boards, the code and its data stay as installed whatever path the command line is given.
Every refusal is one line, exit 2, before anything is written.

The paths aimed at are the shipped centipede8 board and names of this test's own inside
the package; should a refusal ever fail, the fixture puts the board back and removes what
was created (and the test fails), so a regression cannot leave the checkout broken."""
import importlib.util
import json
import os
import shutil
import tomllib
from pathlib import Path

import pytest

from polypod import boards
from polypod.cli import main

PACKAGE = Path(importlib.util.find_spec("polypod").submodule_search_locations[0])
SHIPPED = boards.BOARDS_DIR / "centipede8.toml"
OURS = [boards.BOARDS_DIR / "hostile-test-output", boards.BOARDS_DIR / "hostile-test-output.jsonl",
        boards.BOARDS_DIR / "hostile-test-output.toml", PACKAGE / "lab" / "hostile-test-output",
        PACKAGE / "lab" / "hostile-test-output.jsonl"]
IN_BOARDS, IN_BOARDS_FILE, IN_BOARDS_TOML, IN_LAB, IN_LAB_FILE = (str(p) for p in OURS)
SWEEP = ["experiment", "av-sweep", "--sim", "kinematic", "--legs", "8", "--trials", "1", "--cycles", "0.5"]


def _shipped_board_damaged() -> bool:
    try:
        return tomllib.loads(SHIPPED.read_text())["robot"]["name"] != "centipede8"
    except (OSError, ValueError, KeyError, TypeError):
        return True


@pytest.fixture
def guarded():
    before = SHIPPED.read_bytes()
    assert not any(os.path.lexists(p) for p in OURS)
    yield
    damaged = _shipped_board_damaged()
    if damaged:
        SHIPPED.write_bytes(before)
    created = [p for p in OURS if os.path.lexists(p)]
    for p in created:
        shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
    assert not damaged and not created, (damaged, created)


def refused(capsys, argv, option):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"polypod: error: {option} ") and err.count("\n") == 1, err
    assert "inside the installed polypod package" in err, err
    return err


def test_run_telemetry_over_a_shipped_board_is_refused(capsys, guarded):
    for path in (SHIPPED, IN_BOARDS_FILE):
        refused(capsys, ["run", "--board", "centipede12", "--cycles", "1", "--telemetry", str(path)], "--telemetry")


def test_a_link_outside_the_package_that_points_in_is_refused(capsys, tmp_path, guarded):
    link = tmp_path / "looks-mine.jsonl"
    link.symlink_to(SHIPPED)
    refused(capsys, ["run", "--board", "centipede12", "--cycles", "1", "--telemetry", str(link)], "--telemetry")
    folder = tmp_path / "looks-mine"
    folder.symlink_to(boards.BOARDS_DIR)
    refused(capsys, ["run", "--board", "centipede12", "--cycles", "1", "--telemetry",
                     str(folder / "hostile-test-output.jsonl")], "--telemetry")


@pytest.mark.parametrize("force", [[], ["--force"]])
def test_board_copy_into_the_package_is_refused(capsys, guarded, force):
    refused(capsys, ["board", "copy", "centipede12", str(SHIPPED), *force], "board copy")
    refused(capsys, ["board", "copy", "centipede12", IN_BOARDS_TOML, *force], "board copy")
    refused(capsys, ["board", "copy", "centipede8", str(boards.BOARDS_DIR), *force], "board copy")


def test_board_copy_to_a_folder_of_ones_own_still_works(tmp_path):
    assert main(["board", "copy", "centipede8", str(tmp_path)]) == 0
    assert (tmp_path / "centipede8.toml").read_bytes() == SHIPPED.read_bytes()


@pytest.mark.parametrize("argv,option", [
    ([*SWEEP, "--plot", str(SHIPPED)], "--plot"),
    ([*SWEEP, "--results", str(SHIPPED)], "--results"),
    ([*SWEEP, "--results", IN_LAB_FILE], "--results"),
    (["identify", "--sim", "kinematic", "--sample", "1", "--out", IN_LAB], "--out"),
    (["identify", "--sim", "kinematic", "--sample", "1", "--results", str(PACKAGE / "lab" / "design_space.toml")],
     "--results"),
    (["sim-study", "sample", "1", "--sim", "kinematic", "--out", IN_BOARDS], "--out"),
    (["surrogate", "agreement", "--results", str(SHIPPED)], "--results"),
    (["mjcf", "--board", "centipede8", "--out", str(SHIPPED)], "--out"),
])
def test_every_other_output_option_into_the_package_is_refused(capsys, guarded, argv, option):
    if argv[0] == "surrogate":
        pytest.importorskip("mujoco")
    refused(capsys, argv, option)


def test_plot_into_the_package_is_refused(capsys, tmp_path, guarded):
    tel = tmp_path / "run.jsonl"
    assert main(["run", "--cycles", "1", "--telemetry", str(tel), "--board", "centipede8", "--log-level", "error"]) == 0
    capsys.readouterr()
    refused(capsys, ["plot", str(tel), "--out", IN_BOARDS], "--out")


def test_outputs_beside_the_package_are_not_refused(tmp_path):
    """Only the package itself is protected: a folder whose name begins like it is not it."""
    from polypod.cli.common import package_folders, refuse_overwrite
    root = package_folders()[0]          # the package itself: tools/ in a checkout, site-packages/polypod installed
    with pytest.raises(ValueError) as beside:                     # refused for its missing folder, not as ours
        refuse_overwrite({"--out": root + "-mine/x.png", "--plot": str(tmp_path / "x.png")}, {})
    assert "does not exist" in str(beside.value) and "inside the installed" not in str(beside.value)
    with pytest.raises(ValueError, match="inside the installed polypod package"):
        refuse_overwrite({"--out": str(boards.BOARDS_DIR / "sub" / ".." / "x.png")}, {})


# ------------------------------------------------------------------ the one rule for the files polypod writes
def _specials(tmp_path):
    """What is not a regular file at an output path: (name, path, how to tell it is intact)."""
    import stat
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    target = tmp_path / "mine.txt"
    target.write_text("my own words\n")
    link = tmp_path / "link.urdf"
    link.symlink_to(target)
    folder = tmp_path / "folder.urdf"
    folder.mkdir()
    out = [("a FIFO", fifo, lambda: stat.S_ISFIFO(os.lstat(fifo).st_mode)),
           ("a link", link, lambda: link.is_symlink() and target.read_text() == "my own words\n"),
           ("a folder", folder, lambda: folder.is_dir())]
    if os.geteuid() == 0:                            # a device node like /dev/null, of this test's own
        dev = tmp_path / "null"
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        out.append(("a character device", dev, lambda: stat.S_ISCHR(os.lstat(dev).st_mode)))
    return out


@pytest.mark.parametrize("command", ["urdf", "mjcf"])
def test_a_writer_never_replaces_what_is_not_a_regular_file(tmp_path, capsys, command):
    for what, path, intact in _specials(tmp_path):
        assert main([command, "--board", "centipede8", "--out", str(path)]) == 2, what
        err = capsys.readouterr().err
        assert err.startswith(f"polypod: error: --out {path} ") and err.count("\n") == 1, err
        assert (f"is {what}" if what != "a link" else "is a link") in err and intact(), (what, err)
    assert main([command, "--board", "centipede8", "--out", str(tmp_path / "no" / "such" / "x.xml")]) == 2
    assert "the folder" in capsys.readouterr().err


def test_minus_is_standard_output(capsys):
    assert main(["urdf", "--board", "centipede8", "--out", "-"]) == 0
    out = capsys.readouterr().out
    assert out.lstrip().startswith("<?xml") and "<robot" in out and "wrote" not in out
    assert not os.path.lexists("-")


def test_a_replaced_file_keeps_its_mode_but_never_its_set_id_bits(tmp_path):
    from polypod.boards.files import write_atomic
    path = tmp_path / "x.txt"
    path.write_text("old\n")
    os.chmod(path, 0o6755)                            # set-user-ID and set-group-ID
    write_atomic(path, "new\n")
    assert path.read_text() == "new\n" and oct(os.stat(path).st_mode & 0o7777) == oct(0o755)


def test_outputs_into_a_missing_folder_or_onto_a_folder_are_refused_before_any_trial(tmp_path, capsys):
    import time
    start = time.monotonic()
    argv = [*SWEEP, "--plot", str(tmp_path / "missing" / "sweep.png")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--plot" in err and "does not exist" in err and time.monotonic() - start < 5   # no trial walked
    assert main([*SWEEP, "--targets", str(tmp_path)]) == 2 and "is a folder" in capsys.readouterr().err
    assert main(["run", "--board", "centipede8", "--cycles", "1", "--snapshot", str(tmp_path)]) == 2
    assert "--snapshot" in capsys.readouterr().err


def test_board_copy_and_targets_never_write_through_a_link(tmp_path, capsys):
    target = tmp_path / "elsewhere.toml"
    target.write_text("# someone else's file\n")
    link = tmp_path / "mine.toml"
    link.symlink_to(target)
    assert main(["board", "copy", "centipede8", str(link), "--force"]) == 2
    assert "is a link" in capsys.readouterr().err and target.read_text() == "# someone else's file\n"
    assert main([*SWEEP, "--targets", str(link)]) == 2
    assert "is a link" in capsys.readouterr().err and link.is_symlink()


QUICK_RUN = ["run", "--sim", "kinematic", "--terrain", "flat", "--cycles", "1", "--set", "gait.period_s=0.5"]


@pytest.mark.parametrize("argv, option", [
    (["urdf", "--board", "centipede8", "--out"], "--out"),
    (QUICK_RUN + ["--telemetry"], "--telemetry"),
    (QUICK_RUN + ["--record"], "--record"),
    (["board", "copy", "centipede8"], "board copy"),
])
def test_a_file_that_is_there_is_replaced_only_with_force(tmp_path, capsys, argv, option):
    there = tmp_path / ("there.mcap" if option == "--record" else "there.toml")
    there.write_text("keep me\n")
    assert main([*argv, str(there)]) == 2
    err = capsys.readouterr().err
    assert err == f"polypod: error: {option} {there} is there already: give another path, or --force to replace " \
                  "it\n"
    assert there.read_text() == "keep me\n"
    assert main([*argv, str(there), "--force"]) == 0
    assert there.read_bytes() != b"keep me\n" and there.stat().st_size > 100


def test_results_are_extended_not_refused_and_two_outputs_on_standard_output_are(tmp_path, capsys):
    from polypod.cli.common import refuse_overwrite
    results = tmp_path / "trials.jsonl"
    results.write_text("")
    refuse_overwrite({"--results": str(results)}, {})          # a rerun runs only the missing trials
    for argv, said in ((QUICK_RUN + ["--telemetry", "-", "--record", "-"], "--telemetry and --record are both -"),
                       (QUICK_RUN + ["--telemetry", "-", "--json"], "--telemetry and --json are both -"),
                       (QUICK_RUN + ["--video", "-"], "--video -: a video file is written with seeks"),
                       (SWEEP + ["--results", "-"], "--results -: this option needs a path")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"polypod: error: {said}") and err.count("\n") == 1, err


def test_telemetry_and_a_recording_to_standard_output(tmp_path):
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-m", "polypod", *QUICK_RUN, "--telemetry", "-"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = [json.loads(line) for line in out.stdout.splitlines()]        # nothing but the telemetry's lines
    assert [r["type"] for r in lines][0] == "header" and lines[-1]["type"] == "summary"
    assert "summary: 1 cycle" in out.stderr and "written to standard output" in out.stderr
    rec = subprocess.run([sys.executable, "-m", "polypod", *QUICK_RUN, "--record", "-"], capture_output=True,
                         timeout=120)
    assert rec.returncode == 0, rec.stderr
    (tmp_path / "piped.mcap").write_bytes(rec.stdout)
    from mcap.reader import make_reader
    with open(tmp_path / "piped.mcap", "rb") as f:            # a pipe takes no seeks: still a whole, indexed file
        summary = make_reader(f).get_summary()
    assert summary.chunk_indexes and summary.statistics.message_count > 100
