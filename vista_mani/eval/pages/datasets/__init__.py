"""Data set statistics (``vista-mani datasets stats``): tables, histograms and example route maps.

For each task and split: episode counts, scenes, shortest-path-length statistics; for ObjectNav the
target-category counts; for R2R the rooms crossed, instruction lengths and vocabulary size. Writes
``OUT/STATS.md`` (the tables, with links to the figures), ``OUT/<task>_path_length.png`` (one histogram
per task, all splits overlaid), ``OUT/r2r_instruction_length.png`` and ``OUT/r2r_example_NN.png``: the
first ten R2R episodes of ``val_unseen`` in file order, each a top-down map of its reference path (start,
initial heading, direction arrows, goal, doorways crossed, room labels, the landmarks its instructions
name) with its three instructions printed under the map.

Words are lower-cased runs of letters and digits (an apostrophe may join two runs: "room's"), so
"open-shelf" counts as two words; instruction length is the number of such words. The vocabulary of a
split is the set of distinct words over all instructions (all three per episode) of that split.

Output is deterministic: matplotlib's Agg backend, fixed fonts and sizes, no timestamps in the PNGs.

The stages, one module each: :mod:`.stats` (the statistics of a split), :mod:`.markdown` (STATS.md),
:mod:`.figures` (histograms), :mod:`.route_map` (the example maps) and :mod:`.command` (the CLI).
"""
