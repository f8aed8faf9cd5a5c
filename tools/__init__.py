"""polypod: open firmware for centipede-like multi-legged robots.

One namespace, two sides: the product (`polypod.boards`, `polypod.hal`, `polypod.sim`,
`polypod.firmware`: what runs on the robot or stands in for it) and the lab
(`polypod.lab`: trials, experiments, studies, benches), with the thin command line
`polypod.cli` on both. See ARCHITECTURE.md for the arrows between them.
"""
__version__ = "0.1.0"
