"""What `GammaMVEEstimator` returns for diagnostics, and SAC's α read without touching the loss."""

import pytest
import torch
from _sac import make_sac_loss

from torchrl_gamma.value import sac_alpha


def test_sac_alpha_reads_the_clamped_alpha_without_writing():
    loss = make_sac_loss(2)
    with torch.no_grad():
        loss.log_alpha.fill_(0.3)
    assert torch.equal(sac_alpha(loss), loss._alpha)
    assert not sac_alpha(loss).requires_grad
    loss.max_log_alpha = torch.tensor(0.1)  # as SACLoss(max_alpha=...) stores it
    with torch.no_grad():
        loss.log_alpha.fill_(0.3)
    assert torch.equal(sac_alpha(loss), torch.tensor(0.1).exp())
    assert loss.log_alpha.item() == pytest.approx(0.3)  # not clamped in place
    assert torch.equal(sac_alpha(loss), loss._alpha)  # SACLoss's own reading agrees
