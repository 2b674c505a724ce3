"""``gmmloco train-vae`` / ``eval-vae`` end to end on the synthetic dataset (tiny settings)."""

import json

import numpy as np

from stages import artifact
from stages.vae import load_latent_model

AR_TINY = ["--epochs", "2", "--batch-size", "64", "--set", "train.rollouts=3", "--set", "model.encoder_hidden=[32,16]",
           "--set", "model.decoder_hidden=[16,32,32]", "--set", "eval.horizon_s=1.2", "--set", "eval.slip_rollouts=8",
           "--set", "eval.prior_rollouts=5", "--set", "eval.num_trajectories=1"]
SPLINE_TINY = ["--iterations", "40", "--set", "train.chunk=20", "--set", "model.encoder_hidden=[32,32,16,16]",
               "--set", "model.decoder_hidden=[16,16,32,32]", "--set", "eval.horizon_s=1.0",
               "--set", "eval.num_trajectories=1", "--set", "stats.num_trajectories=2"]


def test_train_vae_autoregressive_resume_force_and_eval(run_cli, synthetic_dataset, tmp_path):
    out = tmp_path / "vae-ar.h5"
    base = ["train-vae", "--model", "autoregressive", "--dataset", synthetic_dataset, "--out", out, *AR_TINY,
            "--no-contact-context"]
    code, stdout, _ = run_cli(*base, "--time-budget", "0.001", "--json")
    assert code == 0, stdout
    r = json.loads(stdout)
    assert r["complete"] is False and r["epochs_done"] == 1 and not out.exists()
    assert (tmp_path / "vae-ar.h5.ckpt.h5").exists()
    code, _, err = run_cli(*base)
    assert code == 2 and "--resume" in err
    code, _, err = run_cli(*base, "--resume", "--set", "train.beta=0.5")
    assert code == 2 and "train.beta" in err  # resume must not change the checkpoint's config
    code, stdout, err = run_cli(*base, "--resume", "--json")
    assert code == 0, err
    r = json.loads(stdout)
    assert r["complete"] and r["epochs"] == 2 and not (tmp_path / "vae-ar.h5.ckpt.h5").exists()
    m = r["metrics"]
    assert set(m["heldout"]["rmse"]) >= {"feet_rel_cm", "base_vel_xy_mps", "yaw_rate_radps", "contact_accuracy"}
    assert {"trained", "untrained", "dataset"} <= set(m["prior_foot_slip"])
    assert m["prior_foot_slip"]["dataset"]["share"] == 0.0  # synthetic stance feet never move
    for name in ("loss", "recon_abs", "recon_rel", "prior_rollouts"):
        assert (tmp_path / "vae-ar_plots" / f"{name}.png").stat().st_size > 1000
    assert json.loads((tmp_path / "vae-ar_plots" / "metrics.json").read_text())["model_id"] == r["model_id"]
    man = artifact.read_manifest(out)
    assert man.kind == "vae" and man.metrics["model_id"] == r["model_id"] and man.config["model"]["contact_in_context"] is False
    assert man.inputs[0]["role"] == "dataset"
    model = load_latent_model(out)
    assert model.kind == "autoregressive" and not model.contact_in_context
    # an existing output is kept without --force
    sha = artifact.sha256_file(out)
    code, _, err = run_cli(*base)
    assert code == 2 and "--force" in err and artifact.sha256_file(out) == sha
    code, stdout, err = run_cli("eval-vae", out, "--dataset", synthetic_dataset, "--plots", tmp_path / "ev", "--json")
    assert code == 0, err
    ev = json.loads(stdout)
    assert ev["model_id"] == r["model_id"]
    np.testing.assert_allclose(ev["metrics"]["heldout"]["rmse"]["feet_rel_cm"], m["heldout"]["rmse"]["feet_rel_cm"], rtol=1e-5)


def test_train_vae_spline_end_to_end(run_cli, synthetic_dataset, tmp_path):
    out = tmp_path / "vae-spline.h5"
    code, stdout, err = run_cli("train-vae", "--model", "spline", "--dataset", synthetic_dataset, "--out", out,
                                *SPLINE_TINY, "--json")
    assert code == 0, err
    r = json.loads(stdout)
    m = r["metrics"]
    paths = m["heldout"]["paths"]
    assert set(paths) == {"encoder_filtered", "encoder_unfiltered", "spline_filtered", "spline_unfiltered"}
    assert m["heldout"]["spline_fit_rmse"]["all"] >= 0
    pv = m["phase_velocity"]
    assert pv["share_negative"] + pv["share_positive"] <= 1.0 and pv["min_rad_per_step"] <= pv["max_rad_per_step"]
    assert len(m["latents"]["per_latent"]) == 10 and m["planner_path"]["param_dim"] > 0
    for name in ("loss", "recon_abs", "recon_rel", "spline_recon_abs", "latent_spline_fit", "filter"):
        assert (tmp_path / "vae-spline_plots" / f"{name}.png").exists()
    model = load_latent_model(out)
    assert model.kind == "spline" and model.stats["dphase_std"] > 0


def test_train_vae_usage_errors(run_cli, synthetic_dataset, tmp_path):
    out = tmp_path / "x.h5"
    code, _, err = run_cli("train-vae", "--model", "gru", "--dataset", synthetic_dataset, "--out", out)
    assert code == 2 and "--model" in err
    code, _, err = run_cli("train-vae", "--model", "spline", "--dataset", synthetic_dataset, "--out", out, "--epochs", "3")
    assert code == 2 and "--iterations" in err
    code, _, err = run_cli("train-vae", "--model", "autoregressive", "--dataset", tmp_path / "none.h5", "--out", out)
    assert code == 3 and "gen-dataset" in err
    code, _, err = run_cli("train-vae", "--model", "autoregressive", "--dataset", synthetic_dataset, "--out", out,
                           "--set", "train.beta=.nan")
    assert code == 2
    code, _, err = run_cli("train-vae", "--model", "autoregressive", "--dataset", synthetic_dataset, "--out", out,
                           "--set", "train.rollouts=40")
    assert code == 2 and "train.rollouts" in err
    code, _, err = run_cli("train-vae", "--model", "autoregressive", "--dataset", synthetic_dataset, "--out", out,
                           "--resume")
    assert code == 2 and "no checkpoint" in err
    code, _, err = run_cli("eval-vae", synthetic_dataset, "--dataset", synthetic_dataset)
    assert code == 3 and "expected 'vae'" in err
    assert not out.exists()
