"""The grasp prior: a 2-component full-covariance Gaussian mixture over training grasp configs (scikit-learn,
as Lu et al.), with a log-density in torch so that grasp synthesis can differentiate through it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from sklearn.mixture import GaussianMixture


def fit_prior(configs: np.ndarray, seed: int = 0, components: int = 2) -> GaussianMixture:
    gmm = GaussianMixture(n_components=components, covariance_type="full", n_init=5, init_params="kmeans",
                          random_state=seed)  # fmt: skip
    return gmm.fit(configs)


class TorchPrior(torch.nn.Module):
    """log g(q) of a fitted mixture, differentiable in q."""

    def __init__(self, gmm: GaussianMixture, side_component: int = 0):
        super().__init__()
        self.side_component = side_component
        """The component most of whose training grasps are side grasps (synthesis seeds are drawn from it)."""
        self.register_buffer("means", torch.as_tensor(gmm.means_, dtype=torch.float64))
        self.register_buffer("prec_chol", torch.as_tensor(gmm.precisions_cholesky_, dtype=torch.float64))
        self.register_buffer("log_weights", torch.as_tensor(np.log(gmm.weights_), dtype=torch.float64))
        self.covariances = np.asarray(gmm.covariances_)

    @staticmethod
    def load(path: Path | str) -> TorchPrior:
        """The prior saved by the train job (prior.npz: weights, means, covariances)."""
        z = np.load(path)
        gmm = GaussianMixture(n_components=len(z["weights"]), covariance_type="full")
        gmm.weights_, gmm.means_, gmm.covariances_ = z["weights"], z["means"], z["covariances"]
        # scikit-learn's own parametrisation: the upper Cholesky factor of each precision
        gmm.precisions_cholesky_ = np.stack(
            [np.linalg.inv(np.linalg.cholesky(c)).T for c in z["covariances"]]
        )
        return TorchPrior(gmm, int(z["side_component"]) if "side_component" in z else 0)

    @torch.no_grad()
    def peak(self) -> float:
        """log g at the best of the component means: about the density's maximum."""
        return float(self(self.means).max())

    def sample(self, component: int | None, n: int, rng: np.random.Generator) -> np.ndarray:
        """[n, D] configs drawn from one component, or from the mixture (None)."""
        if component is not None:
            # the fitted covariances are PSD to float32 rounding, which numpy's 1e-8 check calls a fault
            mean, cov = self.means[component].numpy(), self.covariances[component]
            return rng.multivariate_normal(mean, cov, size=n, check_valid="ignore")
        counts = rng.multinomial(n, np.exp(self.log_weights.numpy()))
        return np.concatenate([self.sample(k, int(c), rng) for k, c in enumerate(counts)])

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        """q [B, D] -> log density [B]."""
        x = q.to(self.means.dtype)
        d = x.shape[-1]
        # y = (x - mu) L for the Cholesky factor L of each precision: log N = -|y|^2/2 + log|L| - d/2 log 2 pi
        y = torch.einsum("bd,kde->bke", x, self.prec_chol) - torch.einsum(
            "kd,kde->ke", self.means, self.prec_chol
        )
        log_det = torch.log(torch.diagonal(self.prec_chol, dim1=-2, dim2=-1)).sum(-1)
        log_n = -0.5 * (y**2).sum(-1) + log_det - 0.5 * d * math.log(2 * math.pi)
        return torch.logsumexp(log_n + self.log_weights, dim=-1).to(q.dtype)
