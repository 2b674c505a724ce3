import numpy as np

from stages.dataset.layout import open_dataset
from stages.robot import representation as R


def test_reader_on_synthetic(synthetic_dataset):
    with open_dataset(synthetic_dataset) as ds:
        assert len(ds) == 6 and ds.fps == 50
        assert ds.names("train") == ds.names()[:-1] and ds.names("valid") == ds.names()[-1:]
        traj = ds.abs_trajectory(ds.names()[0])
        rel = ds.rel(ds.names()[0])
        assert rel.shape == (300, R.REL_DIM)
        back = R.rel_to_abs_from_first(rel, traj.base_pos[0, :2], traj.base_rpy[0, 2], ds.dt)
        np.testing.assert_allclose(back.feet_pos, traj.feet_pos, atol=1e-6)
        assert ds.attrs(ds.names()[0])["fell"] == False  # noqa: E712
