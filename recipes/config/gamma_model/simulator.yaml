# Oracle γ-model (the ablation that separates model error from the estimator's; see
# docs/results/control.md): exact samples of μ(·|s, a; γ) by simulating the
# env (Pendulum, MountainCar, continuous Acrobot) under the live actor. Nothing is trained:
#   python recipes/sac_gmve.py gamma_model=simulator
type: simulator
burn_in_model_gamma: 0.0        # (unused: no training; kept for the config's shared checks)
