"""micrl_planner: M-ICRL adaptation of learned reward and cost priors (see the README)."""

#: The most solver calls ``adapt --budget`` and ``evaluate --budget`` accept (ICRL's default
#: adaptation is 101 calls; a larger number is refused in one line rather than overflowing).
MAX_BUDGET = 100_000
#: The widest planning margin (m) by which the learned cost and the walls may be grown before
#: planning (``adapt --margin``, ``evaluate --margin``, a prior's config['plan']['margin']).
MAX_MARGIN = 1.0
