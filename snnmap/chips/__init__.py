"""Real chips: what target data cannot say (design rules, vendor simulators, configurations).

:mod:`snnmap.chips.base` states the interface a chip module offers, :mod:`snnmap.chips.registry`
finds the one a target names; ``xylo`` and ``speck`` are the built-in chip modules (their rules
in ``xylo_rules`` and ``speck_rules``), ``sanafe`` a cost cross-check for Loihi.
"""
