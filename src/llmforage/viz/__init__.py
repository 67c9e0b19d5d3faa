"""Pictures of recorded data (docs/design.md, "Layers": ``viz``); nothing here drives a simulation.

- ``viz.layout``: the initial arena of a trial, the paper's initial-configuration figure
  (``fig:gazebo-distribution``; one panel or one per distribution).
- ``viz.animate``: GIF/MP4 animations and PNG snapshots of a recorded ``Trajectory``, decisions included.
- ``viz.snapshots``: one robot's pickup -> deposit -> decision as a strip of frames (the paper's Fig. 4).
- ``viz.html``: one self-contained HTML replay viewer per trial (brax's ``io/html.py`` idea) with a
  decision panel.
- ``viz.decisions``: a decision log's records placed in the recorded trial they belong to (by trial seed).
- ``viz.plots``: the paper's box plot (``fig:boxplot``) of deposits and the summary tables behind Sec. 6.
- ``viz.scene``: what they share (colours, off-screen Agg figures, walls and nest).

Submodules are imported on demand so that ``import llmforage.viz`` does not load matplotlib.
"""
