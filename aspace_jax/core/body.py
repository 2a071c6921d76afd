"""The 15-joint, 12-limb stick figure and its direction-cosine posture (thesis ch. 3).

A posture ψ is 12 unit direction vectors (one per limb), i.e. 36 direction cosines
(eq. 3.1-3.3), expressed in the performance frame. Limb lengths are per subject and fixed
in time; forward kinematics turns (ψ, lengths, root position) back into 15 joints.

Joint order (0-based) and limb order are fixed in this module. The hip and shoulder limbs are
centred on the pelvis and on the neck joint respectively, so the tree is rooted at the
pelvis and every other joint hangs off a parent already placed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

JOINTS: tuple[str, ...] = (
    "pelvis",
    "l_hip",
    "r_hip",
    "neck",
    "head",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
    "l_knee",
    "l_heel",
    "r_knee",
    "r_heel",
)
N_JOINTS = 15
JOINT_INDEX = {name: i for i, name in enumerate(JOINTS)}

PELVIS, L_HIP, R_HIP, NECK, HEAD = 0, 1, 2, 3, 4
L_SHOULDER, L_ELBOW, L_WRIST = 5, 6, 7
R_SHOULDER, R_ELBOW, R_WRIST = 8, 9, 10
L_KNEE, L_HEEL, R_KNEE, R_HEEL = 11, 12, 13, 14

#: (name, start joint, end joint); a limb's direction points from start to end.
LIMBS: tuple[tuple[str, int, int], ...] = (
    ("hip", L_HIP, R_HIP),
    ("torso", PELVIS, NECK),
    ("shoulder", L_SHOULDER, R_SHOULDER),
    ("neck", NECK, HEAD),
    ("l_thigh", L_HIP, L_KNEE),
    ("r_thigh", R_HIP, R_KNEE),
    ("l_leg", L_KNEE, L_HEEL),
    ("r_leg", R_KNEE, R_HEEL),
    ("l_arm", L_SHOULDER, L_ELBOW),
    ("r_arm", R_SHOULDER, R_ELBOW),
    ("l_forearm", L_ELBOW, L_WRIST),
    ("r_forearm", R_ELBOW, R_WRIST),
)
N_LIMBS = 12
N_PARAMS = 3 * N_LIMBS
LIMB_NAMES: tuple[str, ...] = tuple(name for name, _, _ in LIMBS)
LIMB_INDEX = {name: i for i, name in enumerate(LIMB_NAMES)}
LIMB_START = np.array([s for _, s, _ in LIMBS])
LIMB_END = np.array([e for _, _, e in LIMBS])

#: Joint sets used by the experiments (§6.3.4: head, left wrist, left heel).
JOINT_SETS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(N_JOINTS)),
    "3": (HEAD, L_WRIST, L_HEEL),
}

EPS = 1e-12


def twin(name: str) -> str:
    """The left-right twin of a joint or limb name ('l_knee' <-> 'r_knee'; others: itself)."""
    side = {"l_": "r_", "r_": "l_"}.get(name[:2])
    return side + name[2:] if side else name


def mirror_matrix() -> np.ndarray:
    """(36,36) M: the direction cosines of the left-right mirror image of a posture
    (the joints' lateral coordinate z negated): left and right limbs swap; a limb between
    a left and a right joint (hip, shoulder line) also reverses.  An involution (M² = I)
    and symmetric, so (I ± M)/2 are the projectors onto the mirror-invariant postures and
    their complement."""

    M = np.zeros((N_PARAMS, N_PARAMS))
    flip = np.diag([1.0, 1.0, -1.0])
    for i, name in enumerate(LIMB_NAMES):
        j = LIMB_INDEX[twin(name)]
        sign = -1.0 if name in ("hip", "shoulder") else 1.0
        M[3 * j : 3 * j + 3, 3 * i : 3 * i + 3] = sign * flip
    return M


def parse_joint_set(spec: str) -> tuple[int, ...]:
    """Joint indices from 'all', '3' or a comma list of joint names ('head,l_wrist')."""
    if spec in JOINT_SETS:
        return JOINT_SETS[spec]
    names = [s.strip() for s in spec.split(",") if s.strip()]
    unknown = [n for n in names if n not in JOINT_INDEX]
    if not names or unknown:
        raise ValueError(
            f"joints: unknown joint name(s) {unknown or spec!r}; expected 'all', '3' or a "
            f"comma list of {', '.join(JOINTS)}"
        )
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"joints: joint(s) {', '.join(dup)} listed twice in {spec!r}; each joint is observed once")
    return tuple(JOINT_INDEX[n] for n in names)


def limb_vectors(joints):
    """Limb vectors end − start.  joints (…,15,3) -> (…,12,3)."""
    joints = jnp.asarray(joints)
    return joints[..., LIMB_END, :] - joints[..., LIMB_START, :]


@jax.jit
def directions(joints):
    """Direction cosines of the 12 limbs (eq. 3.1-3.3).  joints (…,15,3) -> ψ (…,36).

    A zero-length limb (degenerate input) gets the zero vector rather than NaN; a limb
    with a NaN joint stays NaN (missing data must not pass as a direction: downstream
    checks such as `aspace.fit`'s see it).
    """
    v = limb_vectors(joints)
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    u = jnp.where(n > EPS, v / jnp.maximum(n, EPS), jnp.where(jnp.isnan(n), jnp.nan, 0.0))
    return u.reshape(u.shape[:-2] + (N_PARAMS,))


def complete_frames(joints) -> np.ndarray:
    """The frames of joints (T,15,3) that give every joint (a gait-lab file may miss a
    marker for a while; an aSpace takes no posture with a missing joint), on the host."""
    joints = np.asarray(joints)
    return joints[np.isfinite(joints).all(axis=(1, 2))]


def limb_lengths(joints):
    """Per-limb length averaged over all leading (time) axes.  joints (…,15,3) -> (12,)."""
    n = jnp.linalg.norm(limb_vectors(joints), axis=-1)
    return n.reshape((-1, N_LIMBS)).mean(axis=0)


@jax.jit
def normalise_limbs(psi):
    """Rescale each limb's 3-vector of ψ to unit norm (§5.4).  psi (…,36) -> (…,36)."""
    psi = jnp.asarray(psi)
    u = psi.reshape(psi.shape[:-1] + (N_LIMBS, 3))
    n = jnp.linalg.norm(u, axis=-1, keepdims=True)
    # A limb whose reconstruction collapses to zero has no direction; keep it at zero
    # instead of dividing by zero (the joint then coincides with its parent).
    u = jnp.where(n > EPS, u / jnp.maximum(n, EPS), 0.0)
    return u.reshape(psi.shape)


def forward(psi, lengths, root):
    """Forward kinematics.  psi (…,36), lengths (12,) or (…,12), root (…,3) -> (…,15,3).

    The pelvis sits at ``root``; hips and shoulders are placed symmetrically about the
    pelvis and neck along the hip and shoulder limbs; every other joint is its parent
    plus length × direction.  ψ is used as given: call `normalise_limbs` first if it
    does not hold unit vectors.
    """
    psi = jnp.asarray(psi)
    root = jnp.asarray(root)
    u = psi.reshape(psi.shape[:-1] + (N_LIMBS, 3))
    lengths = jnp.asarray(lengths)
    seg = u * lengths[..., :, None]  # (…,12,3)
    hip, torso, shoulder, neck = seg[..., 0, :], seg[..., 1, :], seg[..., 2, :], seg[..., 3, :]
    pelvis = jnp.broadcast_to(root, hip.shape)
    l_hip = pelvis - 0.5 * hip
    r_hip = pelvis + 0.5 * hip
    neck_j = pelvis + torso
    head = neck_j + neck
    l_sh = neck_j - 0.5 * shoulder
    r_sh = neck_j + 0.5 * shoulder
    l_knee = l_hip + seg[..., 4, :]
    r_knee = r_hip + seg[..., 5, :]
    l_heel = l_knee + seg[..., 6, :]
    r_heel = r_knee + seg[..., 7, :]
    l_elb = l_sh + seg[..., 8, :]
    r_elb = r_sh + seg[..., 9, :]
    l_wri = l_elb + seg[..., 10, :]
    r_wri = r_elb + seg[..., 11, :]
    return jnp.stack(
        [pelvis, l_hip, r_hip, neck_j, head, l_sh, l_elb, l_wri, r_sh, r_elb, r_wri, l_knee, l_heel, r_knee, r_heel],
        axis=-2,
    )


def thigh_angle(joints):
    """Signed angle (rad) between the thighs in the sagittal plane, positive when the
    left leg is behind.  joints (…,15,3) in the performance frame (x′ forward, y′ up)
    -> (…,).  Used for walking-cycle segmentation (§4.1.2)."""
    joints = jnp.asarray(joints)
    lt = joints[..., L_KNEE, :] - joints[..., L_HIP, :]
    rt = joints[..., R_KNEE, :] - joints[..., R_HIP, :]
    # angle of each thigh from the downward vertical, measured towards the front (x′)
    la = jnp.arctan2(lt[..., 0], -lt[..., 1])
    ra = jnp.arctan2(rt[..., 0], -rt[..., 1])
    return ra - la
