"""The optimiser's tuning, in one place: :class:`SearchConfig` (its defaults are the values the figures in
docs/density.md were measured with; how each was chosen is in bench/results/density_history.md)."""

from __future__ import annotations

from dataclasses import dataclass, field

from traypack.pack.separator import SeparatorConfig


@dataclass(frozen=True)
class SearchConfig:
    """Tuning of :func:`traypack.pack.optimise.optimise`. Shares are fractions of the time budget; work is counted
    in DFT-grid cells (see :mod:`traypack.pack.search.terminator`)."""

    # -- budget and stopping ---------------------------------------------------------------------------------
    #: work per second of budget (calibrated so that 1 s of budget takes about 1 s on the 2-core development machine)
    work_per_second: float = 2.0e7
    #: the default wall-clock safety cap is ``wall_cap_per_budget`` x budget + ``wall_cap_extra_s`` seconds
    wall_cap_per_budget: float = 3.0
    #: see ``wall_cap_per_budget``
    wall_cap_extra_s: float = 2.0

    # -- phases ----------------------------------------------------------------------------------------------
    #: share of the order search (and the end of ruin and recreate) for lists of up to ``long_list`` objects
    order_share: float = 0.5
    #: share of the order search for longer lists
    order_share_long: float = 0.05
    #: the longest list that gets ``order_share``
    long_list: int = 11
    #: share kept back from the search grid's phases for the tray grid's (two grids only)
    fine_share: float = 0.03
    #: share of the tray grid's strip shortening (two grids only)
    shorten_share: float = 0.05

    # -- work accounting -------------------------------------------------------------------------------------
    #: work per DFT-grid cell of one query of the order search's decoder
    query_work: float = 0.17
    #: a state spectrum (one forward DFT of the grid) counts as this many queries
    state_work: float = 1.0
    #: work per DFT-grid cell of each transform of one insertion (ruin and recreate)
    insert_work: float = 0.11
    #: work per DFT-grid cell of the separator's transforms (strip-length reduction on the search grid)
    sep_work: float = 0.12
    #: work per unit the separator charges on the tray grid (two grids: its local moves)
    shorten_work: float = 0.12

    # -- order search ----------------------------------------------------------------------------------------
    #: a move changes places drawn with weights (place + 1) ** this: mostly the end of the building order
    order_late_bias: float = 3.0
    #: probability that a move swaps two places (else it moves one object to the other place)
    order_swap_p: float = 0.5
    #: probability of accepting an order that places as many objects and is at most ``order_plateau_cells`` longer
    order_plateau_p: float = 0.1
    #: see ``order_plateau_p`` (cells)
    order_plateau_cells: int = 2
    #: lists of up to this many objects stop when every order has been decoded
    order_exhaustive_n: int = 8

    # -- ruin and recreate -----------------------------------------------------------------------------------
    #: cells of padding for the refine moves' kernel variants (finer yaws, sub-cell offsets)
    variant_pad: int = 2
    #: explore moves are kept when the proxy grows by at most this fraction, decaying to 0 over the budget
    explore_temp: float = 0.02
    #: a move is a compress move below this draw, an explore move below ``explore_below``, else a refine move
    compress_below: float = 0.45
    #: see ``compress_below``
    explore_below: float = 0.85
    #: objects a move removes besides those it must (compress, repair), or at most (explore)
    ruin_max: int = 3
    #: probability that the removed objects are re-inserted largest first (else in a random order)
    largest_first_p: float = 0.5
    #: yaws tried per re-insertion (a random subset of the object's kernels, plus its current one)
    insert_yaws: int = 8
    #: kernels per insertion whose contact map is computed (those reaching the shortest lengths)
    contact_kernels: int = 4
    #: kernels within this many cells of the shortest length compete on contact
    contact_tol: int = 4
    #: yaw changes a refine move draws from (degrees; 0 with an offset)
    refine_yaws_deg: tuple[float, ...] = (-7.5, -5.0, -2.5, 2.5, 5.0, 7.5, 0.0)
    #: sub-cell centroid offsets a refine move draws from (cells, each axis)
    refine_offsets: tuple[float, ...] = (0.0, 0.5)
    #: kernel variants a refine move draws
    refine_draws: int = 4

    # -- strip-length reduction ------------------------------------------------------------------------------
    #: random yaws tried per separator move on the search grid, besides the current one
    sep_yaws: int = 2
    #: after a failed attempt, probability that an attempt starts from a disrupted layout (two objects swapped)
    disrupt_p: float = 0.5
    #: the separator's own tuning
    separator: SeparatorConfig = field(default_factory=SeparatorConfig)

    # -- two grids (:mod:`traypack.pack.fine`) ----------------------------------------------------------------
    #: the slide's window: search cells to the left per move
    slide_cols: int = 3
    #: the slide's window: search cells up or down per move
    slide_rows: int = 2
    #: passes of the slide over all objects at most
    slide_passes: int = 50
    #: reach of a tray-grid shortening move, in search cells
    shorten_reach: int = 2

    def order_share_for(self, n: int) -> float:
        """The order search's share for a list of ``n`` objects."""
        return self.order_share if n <= self.long_list else self.order_share_long
