"""Private numerics of the one-hidden-layer network of :mod:`cstrctl.narx`.

The network works on standardised inputs and outputs::

    xs = (x - x_mean) / x_scale
    z  = xs @ W1 + b1            (n, n_hidden)
    h  = act(z)
    o  = h @ W2 + b2             (n,)
    y  = y_mean + y_scale * o

The parameter vector ``theta`` packs ``[W1.ravel(), b1, W2, b2]`` (row-major ``W1`` of
shape ``(n_inputs, n_hidden)``), so ``n_params = n_hidden * (n_inputs + 2) + 1``.
Everything here is vectorised numpy; no Python loops over samples.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from cstrctl._constants import ACTIVATIONS

__all__ = ["ACTIVATIONS", "Net", "activate", "forward_scaled", "jacobian_scaled", "n_params",
           "pack", "unpack", "weight_mask"]


def n_params(n_inputs, n_hidden):
    """Number of weights and biases of an ``n_inputs``-``n_hidden``-1 network."""
    return n_hidden * (n_inputs + 2) + 1


def pack(W1, b1, W2, b2):
    """Concatenate the weights into one parameter vector."""
    return np.concatenate([np.ravel(W1), np.ravel(b1), np.ravel(W2), np.atleast_1d(b2)])


def unpack(theta, n_inputs, n_hidden):
    """Split a parameter vector into ``(W1, b1, W2, b2)`` (views, no copies)."""
    i1 = n_inputs * n_hidden
    W1 = theta[:i1].reshape(n_inputs, n_hidden)
    b1 = theta[i1:i1 + n_hidden]
    W2 = theta[i1 + n_hidden:i1 + 2 * n_hidden]
    b2 = theta[-1]
    return W1, b1, W2, b2


def weight_mask(n_inputs, n_hidden):
    """Boolean mask of the entries of ``theta`` that are weights (not biases)."""
    mask = np.zeros(n_params(n_inputs, n_hidden), dtype=bool)
    i1 = n_inputs * n_hidden
    mask[:i1] = True
    mask[i1 + n_hidden:i1 + 2 * n_hidden] = True
    return mask


def activate(z, activation):
    """Return ``(h, dh/dz)`` for the hidden activation."""
    if activation == "tanh":
        h = np.tanh(z)
        return h, 1.0 - h * h
    h = 0.5 * (1.0 + np.tanh(0.5 * z))  # logistic, overflow-free
    return h, h * (1.0 - h)


def forward_scaled(theta, Xs, n_hidden, activation):
    """Scaled output ``o`` and the pieces the Jacobians need: ``(o, h, dh)``."""
    W1, b1, W2, b2 = unpack(theta, Xs.shape[1], n_hidden)
    h, dh = activate(Xs @ W1 + b1, activation)
    return h @ W2 + b2, h, dh


def jacobian_scaled(theta, Xs, n_hidden, activation, h=None, dh=None, out=None):
    """``d o / d theta``, shape ``(n_samples, n_params)``, analytic and vectorised.

    Written into `out` (an array of that shape whose rows may be strided) when given.
    """
    n, n_in = Xs.shape
    W2 = unpack(theta, n_in, n_hidden)[2]
    if h is None:
        _, h, dh = forward_scaled(theta, Xs, n_hidden, activation)
    i1 = n_in * n_hidden
    J = np.empty((n, n_params(n_in, n_hidden))) if out is None else out
    G = np.multiply(dh, W2, out=J[:, i1:i1 + n_hidden])  # d o / d z, (n, n_hidden)
    first = J[:, :i1].view()
    first.shape = (n, n_in, n_hidden)  # a view of J's columns (raises rather than copy)
    np.multiply(Xs[:, :, None], G[:, None, :], out=first)
    J[:, i1 + n_hidden:i1 + 2 * n_hidden] = h
    J[:, -1] = 1.0
    return J


@dataclass(frozen=True)
class Net:
    """A fitted network with its scalers, evaluated on unscaled inputs and outputs.

    ``f(x) = skip @ x + y_mean + y_scale * o(((x @ transform) - x_mean) / x_scale)``;
    ``transform`` (a fixed linear change of regressor coordinates, e.g. output
    differences) and ``skip`` (a fixed linear term, e.g. ``y(t)`` when the network
    predicts the increment) default to the identity and zero.
    """

    theta: np.ndarray
    n_hidden: int
    activation: str
    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: float
    y_scale: float
    transform: np.ndarray | None = None
    skip: np.ndarray | None = None

    @property
    def n_inputs(self):
        return self.x_mean.size

    def scale(self, X):
        if self.transform is not None:
            X = X @ self.transform
        return (X - self.x_mean) / self.x_scale

    def _linear(self, X):
        return 0.0 if self.skip is None else X @ self.skip

    def predict(self, X):
        """``f(X)`` for ``X`` of shape ``(n, n_inputs)``."""
        o, _, _ = forward_scaled(self.theta, self.scale(X), self.n_hidden, self.activation)
        return self.y_mean + self.y_scale * o + self._linear(X)

    def predict_with_derivatives(self, X, theta_jac=True, out=None):
        """``f(X)``, ``df/dX`` (n, n_inputs) and, optionally, ``df/dtheta`` (n, n_params).

        ``df/dtheta`` is written into `out` (shape (n, n_params)) when given.
        """
        Xs = self.scale(X)
        o, h, dh = forward_scaled(self.theta, Xs, self.n_hidden, self.activation)
        W1, _, W2, _ = unpack(self.theta, self.n_inputs, self.n_hidden)
        dfdx = ((dh * W2) @ W1.T) * (self.y_scale / self.x_scale)
        if self.transform is not None:
            dfdx = dfdx @ self.transform.T
        if self.skip is not None:
            dfdx = dfdx + self.skip
        dfdt = None
        if theta_jac:
            dfdt = jacobian_scaled(self.theta, Xs, self.n_hidden, self.activation, h, dh,
                                   out=out)
            dfdt *= self.y_scale
        return self.y_mean + self.y_scale * o + self._linear(X), dfdx, dfdt

    def with_theta(self, theta):
        return dataclasses.replace(self, theta=np.asarray(theta, dtype=float))

    def unscaled_weights(self):
        """Weights on unscaled inputs: ``f(x) = c + s @ x + v @ act(x @ A + a)``.

        Returns ``(A, a, v, c, s)``.
        """
        W1, b1, W2, b2 = unpack(self.theta, self.n_inputs, self.n_hidden)
        A = W1 / self.x_scale[:, None]
        if self.transform is not None:
            A = self.transform @ A
        a = b1 - (self.x_mean / self.x_scale) @ W1
        v = W2 * self.y_scale
        c = self.y_mean + self.y_scale * b2
        s = np.zeros(self.n_inputs) if self.skip is None else self.skip
        return A, a, v, c, s
