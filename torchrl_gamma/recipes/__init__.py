"""The recipes' building blocks (hydra-free, plain arguments): what recipes/*.py assemble."""
