"""The studies: what the engine below is used for, each knowing its problem and its paper.

The engine (:mod:`gear_harness`'s own modules) runs any method on any problem and stores, reports and exports
the rows; it knows nothing of Wang & Wen or of the gear pair. This wing holds what does:

- :mod:`~gear_harness.studies.reproduce`: the study machinery (stages of a run, what a study reruns);
- :mod:`~gear_harness.studies.paper`: Wang & Wen (2006) reproduced whole (``gear-harness reproduce``);
- :mod:`~gear_harness.studies.table1`: the paper's Table 1 beside ours;
- :mod:`~gear_harness.studies.verdicts`: the paper's claims judged from stored rows;
- :mod:`~gear_harness.studies.steady_state`, :mod:`~gear_harness.studies.traces`: its Figure 3 and the step
  and order traces;
- :mod:`~gear_harness.studies.sweep`, :mod:`~gear_harness.studies.response`,
  :mod:`~gear_harness.studies.sweep_store`: frequency-response sweeps of the gear pair with continuation, the
  classification of each response and the jumps, and their store;
- :mod:`~gear_harness.studies.dynamics`: the frequency-response report (``gear-harness dynamics``).
"""
