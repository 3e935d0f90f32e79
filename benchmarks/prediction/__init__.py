"""Prediction quality: γ-models against Monte-Carlo ground truth (distributions and values)."""
