"""What `pip install .` (plain or editable) puts into site-packages: one top-level
package of ours, `polypod`, and the tests run against it."""
from importlib import metadata
from pathlib import Path

import polypod


def test_the_distribution_has_one_top_level_package():
    dist = metadata.distribution("polypod")
    assert dist.read_text("top_level.txt").split() == ["polypod"]
    # an installed distribution records its files: every module of ours under polypod/
    # (an editable one records only its path hook; from a checkout, metadata may come
    # from the source's egg-info, which records no files: top_level.txt says it there)
    record = dist.read_text("RECORD") or ""
    ours = {Path(line.split(",")[0]).parts[0] for line in record.splitlines()
            if line.split(",")[0].endswith(".py") and not Path(line.split(",")[0]).name.startswith("__editable__")
            and not line.startswith("..")}
    assert ours <= {"polypod"}, ours


def test_the_subpackages_import_under_polypod():
    import polypod.boards
    import polypod.firmware
    import polypod.hal
    import polypod.sim
    names = [m.__name__ for m in (polypod.boards, polypod.hal, polypod.sim, polypod.firmware)]
    assert names == ["polypod.boards", "polypod.hal", "polypod.sim", "polypod.firmware"]
    assert polypod.__version__
