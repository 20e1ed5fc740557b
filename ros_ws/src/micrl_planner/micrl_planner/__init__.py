"""micrl_planner: M-ICRL adaptation of learned reward and cost priors (see the README)."""

#: The most solver calls ``adapt --budget`` and ``evaluate --budget`` accept (ICRL's default
#: adaptation is 101 calls; a larger number is refused in one line rather than overflowing).
MAX_BUDGET = 100_000
