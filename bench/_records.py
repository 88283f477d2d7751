"""Simulated records the benchmarks feed to the shipped monitors (seed 5, fault-free start)."""
from __future__ import annotations


def simulated_record(plant: str, duration: float):
    """``(t, U, Y)`` of ``duration`` simulated seconds of ``plant`` (``"dfim"``: the monitor
    design simulator at 1 kHz; ``"satellite"``: the reproduction's simulator, 0.1 ms RK step)."""
    if plant == "dfim":
        from dfim_fdi import monitor_design as md

        run = md.simulate({"seed": 5, "duration": duration})
        return run["t"], run["u"], run["y"]
    from satellite_fdi.reproduce import _simulate

    rec = _simulate(duration, 1e-4, 5)
    return rec.t, rec.u, rec.y
