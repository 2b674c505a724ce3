"""execute: run plans with the tracking policy in CPU MuJoCo, open loop or as closed-loop MPC (thesis 3.4.6, 4.4)."""
