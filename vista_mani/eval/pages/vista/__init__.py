"""``vista-mani results vista``: VISTA and its four ablations against the baselines, ``docs/results.md``.

Every (agent, split) pair is an ordinary, resumable evaluation run under ``RUNS/<slug>/<split>``, the
layout of ``vista-mani results baselines`` (whose runs this page reuses). The page is built from the
runs' ``episodes.jsonl`` alone. Comparisons are **paired**: a baseline row is restricted to exactly
the episodes the VISTA row ran (the first N of the split, which interleave scenes and categories),
and the difference to VISTA has its own paired bootstrap interval. The agents:

* ``vista`` with the embedded defaults (rules reasoner, diffusion imaginer, filter, calibrated AIS);
* its ablations ``imagination=false``, ``filter=false``, ``ais=false`` and ``cot=false``;
* the baselines: CoW with the learned localizer (+ commonsense), CoW with the privileged ground-truth
  mask (upper bound), random; on R2R-style routes also the privileged oracle.

Nothing here is tuned on val: the AIS thresholds come from train episodes (``vista-mani train ais``),
every other setting is the agent's default. Two val episodes are re-run with ``--video`` and their
traces are rendered to ``docs/episodes/`` for reading.

The stages, one module each: :mod:`.plan` (which agents on which splits), :mod:`.model` (the results
model read from the runs: paired rows, differences, counts), :mod:`.render` (the Markdown),
:mod:`.figures`, :mod:`.episodes` (the step-by-step episode pages) and :mod:`.command` (the CLI).
"""
