"""Periodic orbits: flow maps with exact sensitivities (``flow``), Newton
shooting (``shooting``), Floquet multipliers (``floquet``), continuation
(``continuation``), the global bifurcation of the reduced pendulum Eq. 4.12
(``global_bifurcation``) and the Chaplygin fish's forward-swimming cycle
(``sleigh_orbit``)."""
