"""The optimiser's pieces (:func:`traypack.pack.optimise.optimise` runs them in order).

- :mod:`~traypack.pack.search.config`: every tuning value (:class:`SearchConfig`);
- :mod:`~traypack.pack.search.terminator`: when to stop (work budget, wall-clock cap);
- :mod:`~traypack.pack.search.start`: the constructive start;
- :mod:`~traypack.pack.search.order_search`: phase 1, local search over the building order;
- :mod:`~traypack.pack.search.ruin_recreate` (with :mod:`~traypack.pack.search.inserter`): phase 2;
- :mod:`~traypack.pack.search.strip`: phase 3, strip-length reduction with the separator;
- :mod:`~traypack.pack.search.two_grid`: with a coarser search grid, the tray grid's phase after the search;
- :mod:`~traypack.pack.search.outcome`: what a search did and found.
"""
