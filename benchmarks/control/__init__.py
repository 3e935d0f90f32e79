"""Sample efficiency: SAC against SAC + MVE and SAC + γ-MVE over seeds, at equal env steps."""
