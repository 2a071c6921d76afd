"""Plain NumPy twin of the ASF/AMC forward kinematics, one frame at a time, with 4×4
homogeneous matrices built element by element; plus a writer of cgspeed-style BVH files
from an ASF/AMC pair (test fixture for the BVH reader).

Chain: H_child = H_parent · Trans(parent segment) · C · M · C⁻¹, where a segment is the
bone's ASF direction × length (rest pose, world axes) and H_root = Trans(root) · R_root.
The joint positions are H · [0,0,0,1] (bone start) or H · [seg, 1] (bone end).
"""

import math

import numpy as np

CGSPEED_NAMES = {
    "root": "Hips",
    "lhipjoint": "LHipJoint",
    "lfemur": "LeftUpLeg",
    "ltibia": "LeftLeg",
    "lfoot": "LeftFoot",
    "ltoes": "LeftToeBase",
    "rhipjoint": "RHipJoint",
    "rfemur": "RightUpLeg",
    "rtibia": "RightLeg",
    "rfoot": "RightFoot",
    "rtoes": "RightToeBase",
    "lowerback": "LowerBack",
    "upperback": "Spine",
    "thorax": "Spine1",
    "lowerneck": "Neck",
    "upperneck": "Neck1",
    "head": "Head",
    "lclavicle": "LeftShoulder",
    "lhumerus": "LeftArm",
    "lradius": "LeftForeArm",
    "lwrist": "LeftHand",
    "lhand": "LeftFingerBase",
    "lfingers": "LeftHandIndex1",
    "lthumb": "LThumb",
    "rclavicle": "RightShoulder",
    "rhumerus": "RightArm",
    "rradius": "RightForeArm",
    "rwrist": "RightHand",
    "rhand": "RightFingerBase",
    "rfingers": "RightHandIndex1",
    "rthumb": "RThumb",
}


def _rot4(axis, deg):
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    m = np.eye(4)
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    m[i, i] = c
    m[i, j] = -s
    m[j, i] = s
    m[j, j] = c
    return m


def _trans4(v):
    m = np.eye(4)
    m[0, 3], m[1, 3], m[2, 3] = v
    return m


def read_asf(path):
    """Minimal ASF reader: {'unit', 'bones': {name: {...}}, 'children': {name: [...]}}."""
    text = open(path, "rb").read().decode("latin-1").replace("\r", "")
    bones, children, section, cur = {}, {}, None, None
    unit = 1.0
    for line in text.split("\n"):
        w = line.split()
        if not w or w[0].startswith("#"):
            continue
        if w[0].startswith(":"):
            section = w[0]
            continue
        if section == ":units" and w[0] == "length":
            unit = float(w[1])
        elif section == ":bonedata":
            if w[0] == "begin":
                cur = {"dof": []}
            elif w[0] == "end":
                bones[cur["name"]] = cur
            elif w[0] == "name":
                cur["name"] = w[1]
            elif w[0] == "direction":
                cur["direction"] = [float(x) for x in w[1:4]]
            elif w[0] == "length":
                cur["length"] = float(w[1])
            elif w[0] == "axis":
                cur["axis"] = [float(x) for x in w[1:4]]
                cur["axis_order"] = w[4].lower()
            elif w[0] == "dof":
                cur["dof"] = w[1:]
        elif section == ":hierarchy" and w[0] not in ("begin", "end"):
            children[w[0]] = w[1:]
    return {"unit": unit, "bones": bones, "children": children}


def read_amc_frame(path, frame):
    """Values of one frame (1-based frame number) of an AMC file: {bone: [floats]}."""
    text = open(path, "rb").read().decode("latin-1").replace("\r", "")
    out, inside = {}, False
    for line in text.split("\n"):
        w = line.split()
        if not w:
            continue
        if len(w) == 1 and w[0].isdigit():
            if inside:
                break
            inside = int(w[0]) == frame
            continue
        if inside:
            out[w[0]] = [float(x) for x in w[1:]]
    return out


def _bone_local(bone, values):
    """C · M · C⁻¹ of a bone (4×4), M composed in dof order, first dof applied first."""
    C = np.eye(4)
    for ax, ang in zip(bone["axis_order"], bone["axis"]):
        C = _rot4(ax, ang) @ C
    M = np.eye(4)
    for d, v in zip(bone["dof"], values):
        M = _rot4(d[1], v) @ M
    return C @ M @ np.linalg.inv(C)


def frame_transforms(asf, values):
    """{bone: (H 4×4 at the bone start, segment 3-vector)} for one frame, ASF units."""
    r = values["root"]
    H_root = _trans4(r[:3]) @ _rot4("z", r[5]) @ _rot4("y", r[4]) @ _rot4("x", r[3])
    out = {"root": (H_root, np.zeros(3))}
    todo = [("root", c) for c in asf["children"].get("root", [])]
    while todo:
        par, name = todo.pop()
        bone = asf["bones"][name]
        H_par, seg_par = out[par]
        H = H_par @ _trans4(seg_par) @ _bone_local(bone, values.get(name, [0.0] * len(bone["dof"])))
        out[name] = (H, np.array(bone["direction"]) * bone["length"])
        todo.extend((name, c) for c in asf["children"].get(name, []))
    return out


def joints_ref(asf_path, amc_path, frame):
    """The 15 joints (15,3) in metres, world frame, of one AMC frame (1-based)."""
    asf = read_asf(asf_path)
    tf = frame_transforms(asf, read_amc_frame(amc_path, frame))
    scale = 0.0254 / asf["unit"]

    def at(name, frac):
        H, seg = tf[name]
        return (H @ np.append(frac * seg, 1.0))[:3] * scale

    ends = {
        k: at(b, 1.0)
        for k, b in [
            ("lh", "lhipjoint"),
            ("rh", "rhipjoint"),
            ("ls", "lclavicle"),
            ("le", "lhumerus"),
            ("lw", "lradius"),
            ("rs", "rclavicle"),
            ("re", "rhumerus"),
            ("rw", "rradius"),
            ("lk", "lfemur"),
            ("la", "ltibia"),
            ("rk", "rfemur"),
            ("ra", "rtibia"),
        ]
    }
    head = at("head", 0.5)
    e = ends
    return np.array(
        [
            (e["lh"] + e["rh"]) / 2,
            e["lh"],
            e["rh"],
            (e["ls"] + e["rs"]) / 2,
            head,
            e["ls"],
            e["le"],
            e["lw"],
            e["rs"],
            e["re"],
            e["rw"],
            e["lk"],
            e["la"],
            e["rk"],
            e["ra"],
        ]
    )


def _zyx_degrees(R):
    """Angles (z, y, x) in degrees with R = Rz·Ry·Rx (R a 3×3 or 4×4 rotation)."""
    y = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    x = math.atan2(R[2, 1], R[2, 2])
    z = math.atan2(R[1, 0], R[0, 0])
    return [math.degrees(z), math.degrees(y), math.degrees(x)]


def write_cgspeed_bvh(asf_path, amc_path, out_path, frames):
    """Write a cgspeed-style BVH (Y up, ASF length units) of the given 1-based AMC frames.

    One BVH joint per ASF bone, placed at the bone start and named as in the CMU cgspeed
    conversions; every joint carries 'Zrotation Yrotation Xrotation' except the bones
    without DOFs, which carry none (to exercise joints without channels); the root also
    carries 'Xposition Yposition Zposition' first."""
    asf = read_asf(asf_path)
    order = []  # (name, depth, parent) in depth-first order
    lines = ["HIERARCHY"]

    def emit(name, parent, depth):
        ind = "  " * depth
        order.append(name)
        if name == "root":
            lines.append("ROOT Hips")
            off = [0.0, 0.0, 0.0]
            chans = "CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation"
        else:
            lines.append(f"{ind}JOINT {CGSPEED_NAMES[name]}")
            pb = asf["bones"].get(parent)
            off = [0.0, 0.0, 0.0] if pb is None else [d * pb["length"] for d in pb["direction"]]
            nd = len(asf["bones"][name]["dof"])
            chans = "CHANNELS 3 Zrotation Yrotation Xrotation" if nd else "CHANNELS 0"
        lines.append(f"{ind}{{")
        lines.append(f"{ind}  OFFSET {off[0]:.12g} {off[1]:.12g} {off[2]:.12g}")
        lines.append(f"{ind}  {chans}")
        kids = asf["children"].get(name, [])
        for c in kids:
            emit(c, name, depth + 1)
        if not kids:
            b = asf["bones"][name]
            seg = [d * b["length"] for d in b["direction"]]
            lines.append(f"{ind}  End Site")
            lines.append(f"{ind}  {{")
            lines.append(f"{ind}    OFFSET {seg[0]:.12g} {seg[1]:.12g} {seg[2]:.12g}")
            lines.append(f"{ind}  }}")
        lines.append(f"{ind}}}")

    emit("root", None, 0)
    lines += ["MOTION", f"Frames: {len(frames)}", "Frame Time: 0.00833333"]
    for f in frames:
        vals = read_amc_frame(amc_path, f)
        row = []
        for name in order:
            if name == "root":
                r = vals["root"]
                R = _rot4("z", r[5]) @ _rot4("y", r[4]) @ _rot4("x", r[3])
                row += list(r[:3]) + _zyx_degrees(R)
            elif asf["bones"][name]["dof"]:
                L = _bone_local(asf["bones"][name], vals.get(name, [0.0] * 3))
                row += _zyx_degrees(L)
        lines.append(" ".join(f"{v:.12g}" for v in row))
    with open(out_path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
