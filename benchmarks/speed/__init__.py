"""Speed: the recipes' frames/s and the cost of each γ-model, loss and γ-MVE update."""
