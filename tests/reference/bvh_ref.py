"""Plain-NumPy BVH reader, written apart from `aspace_jax.io.mocap.bvh` (it imports nothing
of the package) to check the files `bvh_write` writes as other BVH readers read them.

The standard reading (MotionBuilder, Blender, bvhio): each joint's local transform is
Trans(t) · R, where t is its OFFSET, except that its position channels, when it has them,
give t instead (a channel replaces the OFFSET's component on its axis); R is the product
of its rotation channels in the order the file lists them, each post-multiplied
(``Zrotation Yrotation Xrotation`` -> Rz · Ry · Rx), angles in degrees.  World =
parent world · local, built here one frame at a time from 4×4 homogeneous matrices."""

import math

import numpy as np


def parse(path):
    """{'names', 'parents', 'offsets', 'channels', 'end_sites', 'frames', 'frame_time'}:
    joints in file order; end_sites[name] = its End Site offset (joints that have one)."""
    text = open(path, "rb").read().decode("latin-1").replace("\r", "")
    head, motion = text.split("MOTION", 1)
    tok = head.replace("{", " { ").replace("}", " } ").split()
    names, parents, offsets, channels, end_sites = [], [], [], [], {}
    stack, i, in_end = [], 0, False
    while i < len(tok):
        w = tok[i]
        if w in ("ROOT", "JOINT"):
            names.append(tok[i + 1])
            parents.append(stack[-1] if stack else None)
            i += 2
        elif w == "End":  # "End Site"
            in_end = True
            i += 2
        elif w == "{":
            if not in_end:
                stack.append(names[-1])
            i += 1
        elif w == "}":
            if in_end:
                in_end = False
            else:
                stack.pop()
            i += 1
        elif w == "OFFSET":
            v = [float(x) for x in tok[i + 1 : i + 4]]
            if in_end:
                end_sites[stack[-1]] = v  # the joint whose block holds the End Site
            else:
                offsets.append(v)
            i += 4
        elif w == "CHANNELS":
            n = int(tok[i + 1])
            channels.append([c.lower() for c in tok[i + 2 : i + 2 + n]])
            i += 2 + n
        else:
            i += 1
    lines = [ln for ln in motion.split("\n") if ln.strip()]
    frame_time = float(lines[1].split(":")[1])
    frames = np.array([[float(x) for x in ln.split()] for ln in lines[2:]])
    return {
        "names": names,
        "parents": parents,
        "offsets": offsets,
        "channels": channels,
        "end_sites": end_sites,
        "frames": frames,
        "frame_time": frame_time,
    }


def _rot(axis, deg):
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    m = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def world_matrices(bvh, frame, replace=True):
    """{joint name: world 4×4} of one frame (0-based), file units.  replace=False reads
    position channels as added to the OFFSET instead (the reading that doubles the bones
    of files repeating their offsets in the channels), for comparison."""
    row = bvh["frames"][frame]
    col = 0
    out = {}
    for name, par, off, chans in zip(bvh["names"], bvh["parents"], bvh["offsets"], bvh["channels"]):
        t = list(off)
        R = np.eye(4)
        for c in chans:
            v = row[col]
            col += 1
            if c.endswith("position"):
                t["xyz".index(c[0])] = v if replace else t["xyz".index(c[0])] + v
            else:
                R = R @ _rot(c[0], v)
        T = np.eye(4)
        T[:3, 3] = t
        local = T @ R
        out[name] = local if par is None else out[par] @ local
    return out


def positions(path, joint_names, head=None, head_fraction=0.5, frames=None, replace=True):
    """World positions (T, len(joint_names), 3), file units, of the named joints' origins
    in ``frames`` (indices; None: all); ``head``: a joint whose point is its origin plus
    ``head_fraction`` of its End Site offset (in its own frame) instead."""
    bvh = parse(path)
    frames = range(len(bvh["frames"])) if frames is None else frames
    out = np.empty((len(frames), len(joint_names), 3))
    for i, f in enumerate(frames):
        W = world_matrices(bvh, f, replace)
        for k, n in enumerate(joint_names):
            local = np.zeros(4)
            local[3] = 1.0
            if n == head:
                local[:3] = head_fraction * np.asarray(bvh["end_sites"][n])
            out[i, k] = (W[n] @ local)[:3]
    return out


#: the body model's 15 joints in their order (written out: this module imports nothing of the package)
JOINTS = (
    "pelvis", "l_hip", "r_hip", "neck", "head", "l_shoulder", "l_elbow", "l_wrist",
    "r_shoulder", "r_elbow", "r_wrist", "l_knee", "l_heel", "r_knee", "r_heel",
)  # fmt: skip

#: the file joints at the 13 measured body joints in the CMU cgspeed BVH names
CMU_NAMES = {
    "l_hip": "LeftUpLeg",
    "r_hip": "RightUpLeg",
    "l_knee": "LeftLeg",
    "r_knee": "RightLeg",
    "l_heel": "LeftFoot",
    "r_heel": "RightFoot",
    "l_shoulder": "LeftArm",
    "r_shoulder": "RightArm",
    "l_elbow": "LeftForeArm",
    "r_elbow": "RightForeArm",
    "l_wrist": "LeftHand",
    "r_wrist": "RightHand",
    "head": "Head",
}


def joints15(path, names=None, scale=1.0, frames=None, replace=True):
    """The body's 15 joints (T,15,3) of a BVH: names[j] = the file joint at body joint j
    (default `CMU_NAMES`; 'head': its origin + half its End Site), the pelvis and the neck
    the midpoints of the hips and of the shoulders; file units × ``scale``."""
    names = CMU_NAMES if names is None else names
    P = positions(path, list(names.values()), head=names["head"], frames=frames, replace=replace) * scale
    out = np.empty((P.shape[0], len(JOINTS), 3))
    for k, joint in enumerate(names):
        out[:, JOINTS.index(joint)] = P[:, k]
    for mid, (a, b) in (("pelvis", ("l_hip", "r_hip")), ("neck", ("l_shoulder", "r_shoulder"))):
        out[:, JOINTS.index(mid)] = 0.5 * (out[:, JOINTS.index(a)] + out[:, JOINTS.index(b)])
    return out
