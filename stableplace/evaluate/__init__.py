"""The paper's evaluation protocol (Sec. V-A, docs/concepts.md): methods, metrics, tables, figures.

:mod:`.metrics` — accuracy and diversity of one object's selected placements, d_to;
:mod:`.hull` — the analytic baselines (quasi-static faces of a convex hull);
:mod:`.methods` — the nine methods and the placements each selects;
:mod:`.objects` — which objects to evaluate and their ground truth;
:mod:`.run` — one object through every method, resumable over many objects;
:mod:`.report` — metrics.json, the tables and the figures.
"""
