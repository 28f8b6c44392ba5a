"""NLP and SDP formulations for observability (Free 2019, §5.4 and extensions).

``fourier_path``        phase-periodic reference paths ``y_ref(φ)`` as Fourier series
``path_constraints``    walls, sensor–vortex, vortex–body/trailing-edge and α limits
``observability_path``  IPOPT: observability-optimal paths (epigraph of λ_min)
``sensor_placement``    cvxpy E-optimal SDP relaxation, rounding, swaps, brute force
"""
