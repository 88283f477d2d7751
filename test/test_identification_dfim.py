"""End-to-end DFIM identification on short data: report shape, model file, command line."""
import json

import numpy as np

from dfim_fdi.identify import DfimIdentificationConfig, identify_dfim
from fdi_monitor.cli import main
from fdi_monitor.multimodel import DecoupledMultiModel

CH = ("speed", "i_rd", "i_rq")


def test_identify_dfim_short_run_report_shape():
    out = identify_dfim(DfimIdentificationConfig(duration=20.0, seed=3, validation_seed=4))
    n = out.report["nrmse"]
    for kind in ("one_step", "free_run"):
        for which in ("multimodel", "global"):
            assert set(n[kind][which]) == set(CH)
    mm = out.model
    assert mm.output_units == ("rpm", "A", "A") and mm.input_names == ("f_r",)
    assert np.allclose(mm.M, 0.2 * np.eye(3)) and mm.sample_time == 1e-3
    assert mm.max_spectral_radius() < 0.999
    # even on 20 s the multi-model predicts one step ahead within the paper's Table 2
    assert all(n["one_step"]["multimodel"][c] <= out.report["table2"][c] for c in CH)
    # physics: every local speed gain is close to −60/N_p = −30 rpm/Hz (docs/method.md §3)
    gains = np.array(out.report["model"]["local_steady_gain"])[:, 0]
    assert np.all(np.abs(gains + 30.0) < 1.5)
    assert mm.provenance["data"]["validation"]["seed"] == 4


def test_identify_command_writes_model_report_and_plots(tmp_path, capsys):
    model, report, plots = tmp_path / "m.yaml", tmp_path / "r.json", tmp_path / "plots"
    rc = main(["identify", "dfim", "--out", str(model), "--report", str(report), "--plots", str(plots),
               "--duration", "12", "--seed", "5", "--validation-seed", "6"])
    assert rc == 0
    text = model.read_text()
    assert "fdi-monitor identify dfim --out" in text.splitlines()[2]
    mm = DecoupledMultiModel.load(model)
    rep = json.loads(report.read_text())
    assert rep["command"] == mm.provenance["command"]
    assert set(rep["nrmse"]["free_run"]["global"]) == set(CH)
    assert sorted(p.name for p in plots.glob("*.png")) == [
        "fig2_speed.png", "fig3_i_rd.png", "fig4_i_rq.png", "fig5_global_vs_multimodel.png", "validities.png"]
    assert "NRMSE one_step multimodel" in capsys.readouterr().out
    # bad option: clear message, exit code 2
    assert main(["identify", "dfim", "--out", str(model), "--report", str(report), "--seed", "1",
                 "--validation-seed", "1", "--duration", "5"]) == 2
