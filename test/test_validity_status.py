"""/diagnostics says why when the shipped DFIM monitor's validity rule acts (docs/validity.md):
'outside model validity' with the score and the variable, and 'implausible measurement' for a
sensor that stays implausible; the same statuses through the live path and the batch path."""
import numpy as np

from fdi_monitor.pipeline import ObserverApp, ObserverConfig, preset_parameters
from fdi_monitor.pipeline.status import ERROR, WARN


def _block(n, seed=31):
    from dfim_fdi.registration import DfimAdapter

    return DfimAdapter(seed, "monitoring", {}, None).next_block(n)


def _feed(block, live):
    app = ObserverApp(ObserverConfig.from_params(preset_parameters("dfim")))
    ts = np.round(block["t"] * 1e9).astype(np.int64) - int(round(block["t"][0] * 1e9))
    U = np.array([app.mapping(1).convert(u).values for u in block["u"]], float)
    Y = np.array([app.mapping(0).convert(y).values for y in block["y"]], float)
    if not live:
        return ts, app.core.process_batch(ts.tolist(), U, Y)
    return ts, [app.core.offer(int(t), u, y) for t, u, y in zip(ts, U, Y)]


def _statuses(outs):
    return [(o.stamp_ns, o.statuses) for o in outs if o.statuses]


def test_outside_the_identification_data_is_reported_not_alarmed():
    block = _block(6000)
    rpm = 1.0 / 9.549296585513721   # topic speed is rad/s; the envelope's speed range tops at ~246 rpm
    block["y"][3000:4500, 0] += 400.0 * rpm
    for live in (True, False):
        ts, outs = _feed(block, live)
        st = _statuses(outs)
        outside = [recs for t, recs in st if 3.1e9 <= t < 5.5e9]   # outside, then the 1 s hold
        assert outside and all(r.level == WARN and r.message.startswith("outside model validity")
                               for recs in outside for r in recs)
        during = [dict(recs[0].values) for t, recs in st if 3.1e9 <= t < 4.5e9]
        assert during and all(float(v["validity_score"]) > 1.0 and v["validity_variable"].startswith("speed")
                              for v in during)
        # no sensor-fault ERROR before, during, or in the hold after the excursion (after it
        # the monitor reports its own transient again: the cost documented in docs/validity.md)
        assert not any(r.level >= ERROR for t, recs in st if t < 5.5e9 for r in recs)
    assert _statuses(_feed(block, True)[1]) == _statuses(_feed(block, False)[1])


def test_a_sensor_that_stays_implausible_is_that_sensors_fault():
    block = _block(4000)
    block["y"][2000:2100, 0] = 1e200
    ts, outs = _feed(block, True)
    st = _statuses(outs)
    flagged = [(t, recs) for t, recs in st if recs[0].message.startswith("implausible measurement")]
    assert flagged and all(2.0e9 <= t <= 2.2e9 for t, _ in flagged)
    assert all(recs[0].level == ERROR for _, recs in flagged)
    assert all(r.level < ERROR for _, recs in flagged for r in recs[1:])     # only the speed sensor
    # the monitor stayed finite: once the sensor is back, the speed channel recovers
    late = [recs for t, recs in st if t >= 3.8e9]
    assert late and all(r.level < ERROR for recs in late for r in recs)


def test_an_unmeasured_load_beyond_the_data_is_reported_not_alarmed():
    """+50 % mean load (the load rule of docs/validity.md): WARN 'outside model validity' naming
    the load, no sensor-fault ERROR; live == batch."""
    from dfim_fdi import robustness as rb
    from dfim_fdi.plant import DfimSimulator
    from dfim_fdi.registration import DfimAdapter

    adapter = DfimAdapter(610, "monitoring", {}, None)
    adapter.sim = DfimSimulator(seed=610, scenario="monitoring", load=rb._LOAD_PLUS50)
    block = adapter.next_block(12000)
    for live in (True, False):
        ts, outs = _feed(block, live)
        st = _statuses(outs)
        assert not any(r.level >= ERROR for t, recs in st if t >= 1e9 for r in recs)
        load = [dict(r.values) for t, recs in st for r in recs
                if r.level == WARN and r.message.startswith("outside model validity")]
        assert load and all(v["validity_variable"] == "load (unmeasured)" for v in load)
    assert _statuses(_feed(block, True)[1]) == _statuses(_feed(block, False)[1])
