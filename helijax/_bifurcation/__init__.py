"""Bifurcations: branches of equilibria and of cycles in one parameter, their bifurcations, and curves in two.

Any field ``f(t, y, args)``. :mod:`.continuation` continues equilibria (fold and Hopf points,
and their curves in two parameters); :mod:`.shooting` finds cycles and their Floquet
multipliers; :mod:`.cycle_branches` continues cycles (fold, period doubling, Neimark-Sacker);
:mod:`.cycle_curves` continues those bifurcations in two parameters;
:mod:`.cli` is ``helijax continue``. See docs/architecture.md.
"""
