"""polypod: open firmware for centipede-like multi-legged robots.

One namespace, two sides: the product (`polypod.boards`, `polypod.hal`, `polypod.sim`,
`polypod.firmware`: what runs on the robot or stands in for it) and the lab
(`polypod.lab`: trials, experiments, studies, benches), with the thin command line
`polypod.cli` on both. See ARCHITECTURE.md for the arrows between them.
"""
__version__ = "0.1.0"


def install_hint(extra: str) -> str:
    """The command that adds an optional extra to this installation: from the folder it
    was installed from (a checkout, as the README installs it) when pip recorded one."""
    import json
    import shlex
    import sys
    from importlib import metadata
    url = ""
    for dist in metadata.distributions(name="polypod"):      # (a checkout's egg-info records none)
        try:
            url = json.loads(dist.read_text("direct_url.json") or "{}").get("url", "")
        except ValueError:
            continue
        if url:
            break
    source = url[len("file://"):] if url.startswith("file://") else "polypod"
    return f"{shlex.quote(sys.executable)} -m pip install {shlex.quote(f'{source}[{extra}]')}"
