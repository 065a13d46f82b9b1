"""Research studies: scripts that answer a question about the method with a measurement (each
has a command line, `--quick`, and prints `key = value` headline lines last).

- `delan_panda`: the learned model's accuracy on the closed-form two-link arm and the MuJoCo
  Panda (base, then residual variants on payload data), and its speed.
- `dynamics_subsampling`: whether training OSCAR's online dynamics step on a subset of each PPO
  minibatch costs accuracy at equal steps.
- `impedance`: the gains (stiffness, damping ratio) a variable-impedance policy commands on the
  train and zero-shot states, per controller and seed of a grid.
- `residual_effect`: a trained run's frozen base alone against base + residual on the policy's
  own samples.

    python -m oscar.experiments.studies.delan_panda --quick
"""
