"""``a2j demo``: synthetic NYU-layout hands → a small A2J trained on the CPU → test-set numbers.

For a new user with nothing downloaded: every step uses the code paths of the real commands
(``a2j synth`` writes the native NYU layout, ``a2j train`` trains, ``a2j test`` predicts).

The demo does a fixed amount of work — a fixed number of frames and epochs, one CPU thread
count, a fixed seed — so its figure does not depend on the machine's load: the same settings
give the same mean error on a busy or an idle machine (only the time differs). It reports its
figure and its time; a progress bar over the whole training shows the time left.

The trivial baseline that the demo must beat: the mean training pose in crop coordinates
(:mod:`a2j.demo.baseline`).

Modules: ``settings`` (``DemoSettings``, what the command line reads), ``config`` (the training
config), ``run`` (``run_demo``), ``baseline``, ``callbacks``, ``figures``, ``cpuload``. This package
imports only ``settings``, so that ``a2j --help`` stays light; ``from a2j.demo.run import run_demo``.
"""

from __future__ import annotations

from a2j.demo.settings import DemoSettings

__all__ = ["DemoSettings"]
