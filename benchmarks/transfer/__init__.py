"""Reward transfer: one γ-model's values for many rewards against per-reward critics."""
