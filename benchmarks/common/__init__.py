"""What every benchmark shares: the Ray runner, rliable statistics, CSV files, timing, the
recipe's configuration, named protocols and the ``meta.json`` each output folder gets."""
