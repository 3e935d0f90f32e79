"""Infrastructure: what the Ray sweep runner and the recipe's collectors cost."""
