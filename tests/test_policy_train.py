"""End to end on CPU: a tiny PPO run through `gmmloco train-policy` improves its return; the artifact
loads and acts like Brax's policy; training resumes; `gmmloco eval-policy` tracks references in CPU MuJoCo.

The two training runs are subprocesses sharing a JAX persistent compilation cache, so the resumed run
reuses the first run's compiled programs (same config, seed and scan lengths)."""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from stages import artifact

#: ~7 min on 2 cores: two train-policy runs, each compiling the MJX training step
pytestmark = pytest.mark.full

TINY = {
    "env": {
        "episode_length": 50,
        "action_delay_prob": 0.0,
        "obs_noise": {"enabled": False},
        "push": {"enabled": False},
        "ref_jump": {"enabled": False},
        "init_noise": {"enabled": False},
    },
    "randomization": {"enabled": False},
    "network": {"value_hidden": [64, 64]},
    "ppo": {"num_envs": 16, "batch_size": 16, "num_minibatches": 4, "unroll_length": 10, "num_updates_per_batch": 2,
            "eval_every": 10000, "num_eval_envs": 16, "deterministic_eval": False},
}
STEPS = 40000  # 4 epochs of 16 PPO updates x 640 env steps


def _gmmloco(*args, env):
    proc = subprocess.run([sys.executable, "-m", "gmmloco_cli", *map(str, args)], capture_output=True, text=True,
                          timeout=900, env={**os.environ, **env})
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, synthetic_dataset):
    d = tmp_path_factory.mktemp("policy")
    cfg = d / "tiny.yaml"
    cfg.write_text(yaml.safe_dump(TINY))
    env = {"JAX_COMPILATION_CACHE_DIR": str(d / "jax-cache"), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1"}
    out, resumed = d / "policy.h5", d / "resumed.h5"
    first = _gmmloco("train-policy", "--dataset", synthetic_dataset, "--out", out, "--config", cfg,
                     "--timesteps", STEPS, "--seed", 3, "--json", env=env)
    second = _gmmloco("train-policy", "--dataset", synthetic_dataset, "--out", resumed, "--resume", out,
                      "--timesteps", 10240, "--set", "ppo.eval_every=10240", "--json", env=env)
    return d, cfg, out, first, resumed, second


def test_tiny_ppo_improves_its_return(trained):
    from stages.policy.store import load_output

    _, _, out, first, _, _ = trained
    assert first["env_steps_total"] >= STEPS and not first["stopped_by_time_limit"]
    curves = load_output(out).curves
    ret = curves["eval.episode_reward"]
    assert len(ret) == 5 and np.all(np.isfinite(ret))
    assert ret[-1] > ret[0] + 0.05 * abs(ret[0]), ret
    assert np.all(np.diff(curves["step"]) > 0)
    for k in ("base_xy_err_m", "base_angle_err_rad", "feet_err_m", "contact_match", "training.sps"):
        assert k in curves
    assert (out.with_name("policy_curves.png")).stat().st_size > 1000


def test_artifact_manifest_and_contents(trained, synthetic_dataset):
    _, _, out, first, _, _ = trained
    m = artifact.read_manifest(out)
    assert m.kind == "policy" and m.seed == 3
    assert m.inputs[0]["role"] == "dataset" and m.inputs[0]["sha256"] == artifact.sha256_file(synthetic_dataset)
    assert m.config["network"]["policy_hidden"] == [32, 32, 32, 32]
    assert m.metrics["env_steps_total"] == first["env_steps_total"]
    with artifact.open_artifact(out, "policy") as a:
        assert set(a["params"]) == {"normalizer", "policy", "value"}
        assert a["params/normalizer/mean/state"].shape == (120,)


def test_save_load_gives_brax_identical_actions(trained):
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    from stages.policy.networks import make_network_factory
    from stages.policy.store import load_output, load_policy
    from stages.policy.train import params_from_tree

    _, _, out, _, _, _ = trained
    output = load_output(out)
    policy = load_policy(out)
    net = output.config["network"]
    factory = make_network_factory(net["policy_hidden"], net["value_hidden"], net["layer_norm"])
    nets = factory({"state": (120,), "privileged_state": (192,)}, 12, preprocess_observations_fn=running_statistics.normalize)
    make_policy = ppo_networks.make_inference_fn(nets)
    brax_policy = make_policy(params_from_tree(output.params), deterministic=True)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(8, 120)).astype(np.float32)
    a_brax, _ = brax_policy({"state": jnp.asarray(obs), "privileged_state": jnp.zeros((8, 192))}, jax.random.PRNGKey(0))
    a_ours = policy.act(obs)
    assert a_ours.shape == (8, 12) and np.all(np.abs(a_ours) <= 1.0)
    np.testing.assert_allclose(a_ours, np.asarray(a_brax), atol=1e-6)  # float32, other op order
    # reloading gives the very same function (batched the same way: a single row may round differently)
    np.testing.assert_array_equal(load_policy(out).act(obs), a_ours)
    np.testing.assert_allclose(load_policy(out).act(obs[0]), a_ours[0], atol=1e-6)
    assert np.abs(a_ours).std() > 0


def test_resume_continues_step_count_and_curves(trained):
    from stages.policy.store import load_output

    _, _, out, first, resumed, second = trained
    print(f"first run {first['seconds']} s, resumed run {second['seconds']} s")
    assert second["env_steps_total"] == first["env_steps_total"] + second["env_steps_this_run"]
    assert second["invocations"] == 2
    a, b = load_output(out), load_output(resumed)
    assert len(b.curves["step"]) == len(a.curves["step"]) + 1
    assert b.curves["step"][-1] == second["env_steps_total"]
    m = artifact.read_manifest(resumed)
    assert m.metrics["resumed_from_sha256"] == artifact.sha256_file(out)
    assert m.config["ppo"]["num_timesteps"] == 10240


def test_eval_policy_tracks_held_out_references(trained, synthetic_dataset, run_cli):
    _, _, out, _, _, _ = trained
    code, stdout, stderr = run_cli("eval-policy", "--policy", out, "--dataset", synthetic_dataset, "--num", 1, "--json")
    assert code == 0, stderr
    r = json.loads(stdout)
    assert r["episodes"] == 1 and 0.0 <= r["survival_rate"] <= 1.0
    for k in ("base_pos_err_m", "base_angle_err_rad", "feet_err_m", "contact_match"):
        assert np.isfinite(r[k]) and r[k] >= 0.0
    assert r["per_episode"][0]["name"] == "traj_00005"  # the validation split of the fixture
    code, stdout, _ = run_cli("eval-policy", "--policy", out, "--dataset", synthetic_dataset, "--num", 1, "--pushes",
                              "--model", "scene_mjx", "--json")
    assert code == 0 and json.loads(stdout)["pushes"] is True


def test_cli_errors_are_one_line_and_keep_outputs(trained, synthetic_dataset, run_cli):
    _, cfg, out, _, _, _ = trained
    before = artifact.sha256_file(out)
    code, _, err = run_cli("train-policy", "--dataset", synthetic_dataset, "--out", out, "--config", cfg)
    assert code == 2 and "--force" in err
    assert artifact.sha256_file(out) == before
    code, _, err = run_cli("train-policy", "--dataset", synthetic_dataset, "--out", out.with_name("x.h5"), "--timesteps", 0)
    assert code == 2 and "timesteps" in err
    code, _, err = run_cli("train-policy", "--dataset", synthetic_dataset, "--out", out.with_name("x.h5"),
                           "--set", "ppo.num_envs=7")
    assert code == 2 and "multiple" in err
    code, _, err = run_cli("train-policy", "--dataset", synthetic_dataset, "--out", out.with_name("x.h5"), "--resume",
                           synthetic_dataset)
    assert code == 3 and "policy" in err
    code, _, err = run_cli("train-policy", "--dataset", out, "--out", out.with_name("x.h5"), "--config", cfg)
    assert code == 3 and "dataset" in err
    assert not out.with_name("x.h5").exists()
    code, _, err = run_cli("eval-policy", "--policy", synthetic_dataset, "--dataset", synthetic_dataset)
    assert code == 3
    code, _, err = run_cli("eval-policy", "--policy", out, "--dataset", synthetic_dataset, "--num", 0)
    assert code == 2 and "--num" in err
