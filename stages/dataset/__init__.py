"""gen-dataset: Go2 reference walking motions from a gait -> SRBD MPC -> swing -> WBC stack (thesis 3.1)."""
