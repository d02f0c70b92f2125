"""Quaternion and pose algebra against closed forms."""
import math

import numpy as np
import torch

from dslo_ref.geometry import (compose_residual, norm_from_d2, quat_conjugate, quat_mul,
                               quat_normalize, quat_to_matrix, squared_distance, warp,
                               pairwise_squared_distance)


def axis_angle(axis, angle):
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    return torch.tensor([math.cos(angle / 2), *(math.sin(angle / 2) * axis)], dtype=torch.float64)


def rodrigues(axis, angle):
    """R = I + sin(a) K + (1 - cos(a)) K^2, the closed form of a rotation about a unit axis."""
    k = np.asarray(axis, dtype=np.float64)
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_rotation_about_z_closed_form():
    a = 0.7
    R = quat_to_matrix(axis_angle([0, 0, 1], a)).numpy()
    expect = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, expect, atol=1e-12)


def test_rotation_matches_rodrigues():
    for axis, angle in (([1, 2, 3], 0.4), ([-1, 0.5, 0.2], 2.5), ([0, 1, 0], -1.2)):
        R = quat_to_matrix(axis_angle(axis, angle)).numpy()
        np.testing.assert_allclose(R, rodrigues(axis, angle), atol=1e-12)


def test_product_is_composition_of_rotations():
    q1, q2 = axis_angle([1, 2, 3], 0.4), axis_angle([-2, 1, 0.5], 1.1)
    R12 = quat_to_matrix(quat_mul(q1, q2)).numpy()
    np.testing.assert_allclose(R12, quat_to_matrix(q1).numpy() @ quat_to_matrix(q2).numpy(),
                               atol=1e-12)
    # Same axis: angles add.
    np.testing.assert_allclose(quat_mul(axis_angle([0, 0, 1], 0.3), axis_angle([0, 0, 1], 0.5)),
                               axis_angle([0, 0, 1], 0.8), atol=1e-12)


def test_conjugate_is_inverse_and_normalize():
    q = axis_angle([3, -1, 2], 0.9)
    np.testing.assert_allclose(quat_mul(q, quat_conjugate(q)), [1, 0, 0, 0], atol=1e-12)
    n = quat_normalize(torch.tensor([2.0, 0.0, 0.0, 0.0]))
    assert n.tolist() == [1.0, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(quat_normalize(torch.tensor([1.0, 1.0, 1.0, 1.0])), [0.5] * 4)


def test_compose_residual_equals_two_warps():
    """(q, t) = residual o current must map x like warp(warp(x; q_c, t_c); q_d, t_d)."""
    q_c, q_d = axis_angle([1, 0, 1], 0.2)[None], axis_angle([0, 1, 2], -0.3)[None]
    t_c = torch.tensor([[0.5, -1.0, 2.0]], dtype=torch.float64)
    t_d = torch.tensor([[0.1, 0.2, -0.3]], dtype=torch.float64)
    x = torch.randn(1, 20, 3, dtype=torch.float64)
    q, t = compose_residual(q_d, t_d, q_c, t_c)
    np.testing.assert_allclose(warp(x, q, t), warp(warp(x, q_c, t_c), q_d, t_d), atol=1e-12)
    # The closed form of a translation-only residual over a pure rotation.
    q, t = compose_residual(torch.tensor([[1.0, 0, 0, 0]], dtype=torch.float64), t_d, q_c, t_c)
    np.testing.assert_allclose(q, q_c, atol=1e-15)
    np.testing.assert_allclose(t, t_c + t_d, atol=1e-15)


def test_warp_matches_matrix_product():
    q = axis_angle([1, 1, 0], 0.6)[None].float()
    t = torch.tensor([[1.0, 2.0, 3.0]])
    x = torch.randn(1, 50, 3)
    expect = x[0].double().numpy() @ quat_to_matrix(q)[0].double().numpy().T + [1, 2, 3]
    np.testing.assert_allclose(warp(x, q, t)[0].numpy(), expect, atol=1e-5)


def test_squared_distance_operation_order():
    a = torch.tensor([[0.1, 0.2, 0.3]])
    b = torch.tensor([[1.7, -0.4, 2.9]])
    d = (a - b)[0]
    assert squared_distance(a, b).item() == ((d[0] * d[0] + d[1] * d[1]) + d[2] * d[2]).item()
    q, p = torch.randn(2, 30, 3), torch.randn(2, 40, 3)
    assert torch.equal(pairwise_squared_distance(q, p), squared_distance(q[:, :, None], p[:, None]))


def test_norm_from_d2_value_and_gradient_at_zero():
    d2 = torch.tensor([0.0, 4.0], requires_grad=True)
    n = norm_from_d2(d2)
    assert n.tolist() == [0.0, 2.0]
    n.sum().backward()
    assert d2.grad.tolist() == [0.0, 0.25]
