"""The studies: what the engine below is used for, each knowing its problem and its paper.

The engine (:mod:`gear_harness`'s own modules) runs any method on any problem and stores, reports and exports
the rows; it knows nothing of Wang & Wen or of the gear pair. This wing holds what does:

- :mod:`~gear_harness.studies.reproduce`: the study machinery (stages of a run, what a study reruns);
- :mod:`~gear_harness.studies.catalog`: the studies ``reproduce`` knows, by name;
- :mod:`~gear_harness.studies.paper`: Wang & Wen (2006) reproduced whole (``gear-harness reproduce``);
- :mod:`~gear_harness.studies.table1`: the paper's Table 1 beside ours;
- :mod:`~gear_harness.studies.verdicts`: the paper's claims judged from stored rows, and
  :mod:`~gear_harness.studies.comparison`: what the claims compare (the tie band, the families, reading rows);
- :mod:`~gear_harness.studies.steady_state`, :mod:`~gear_harness.studies.traces`: its Figure 3 and the step
  and order traces;
- :mod:`~gear_harness.studies.sweep`: frequency-response sweeps of the gear pair with continuation, on
  :mod:`~gear_harness.studies.sweep_spec` (the spec and the point), :mod:`~gear_harness.studies.response`
  (the classification of each response, and the jumps) and :mod:`~gear_harness.studies.sweep_store` (their
  store, on the engine's :mod:`gear_harness.points`);
- :mod:`~gear_harness.studies.dynamics`: the frequency-response report (``gear-harness dynamics``).
"""
