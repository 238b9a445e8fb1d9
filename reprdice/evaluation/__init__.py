"""How policies and representations are measured (floor 2, below the algorithms).

- :mod:`~reprdice.evaluation.episodes`: the batched episode runner, many episodes of one
  policy with one policy call per time step.
- :mod:`~reprdice.evaluation.protocol`: the paper's evaluation protocol (returns, raw and
  normalised, task metrics, action errors).
- :mod:`~reprdice.evaluation.reference_returns`: the shipped experts' manifest, the
  reference of the normalised score.
- :mod:`~reprdice.evaluation.recording`: one episode recorded with its simulator state, for
  playback without the simulator.
- :mod:`~reprdice.evaluation.ranking`: the ranking diagnostics of a dynamics
  representation.
"""
