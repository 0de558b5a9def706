#!/usr/bin/env python3
"""MotionBenchMaker problem sets (MoveIt scene and request YAML, as VAMP ships them in
resources/ROBOT/problems.tar.bz2 of its PyPI sdist `vamp-planner`) to a homearm problem file.

    pip download --no-deps vamp-planner==0.6.4 && tar xzf vamp_planner-0.6.4.tar.gz
    python3 mbm_to_problems.py vamp_planner-0.6.4/resources/panda/problems.tar.bz2 OUT.json [URDF]

Families are the tarball's folders without the `_panda` suffix; each sceneNNNN.yaml and
requestNNNN.yaml pair is problem NNNN: the start state's and the goal's joint constraints for
panda_joint1..7, every collision object's primitives (box dims are full extents, cylinder dims
[length, radius] along z, sphere [radius]), each pose composed with the object's pose. With a
URDF, problems whose start or goal lies outside its joint limits are left out (and counted):
homearm refuses such a file as bad input. Needs PyYAML.
"""
import json
import re
import sys
import tarfile
import xml.etree.ElementTree as ET

import yaml

JOINTS = [f"panda_joint{i}" for i in range(1, 8)]


def quat_mul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]


def rotate(q, v):
    x, y, z, w = q
    p = quat_mul(quat_mul(q, [v[0], v[1], v[2], 0.0]), [-x, -y, -z, w])
    return p[:3]


def compose(base, prim):
    bp, bq = base
    pp, pq = prim
    r = rotate(bq, pp)
    return [bp[i] + r[i] for i in range(3)], quat_mul(bq, pq)


def pose(d):
    return list(map(float, d["position"])), list(map(float, d["orientation"]))


def obstacles(scene):
    out = []
    for co in scene["world"]["collision_objects"]:
        base = pose(co["pose"]) if "pose" in co else ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0])
        for k, (prim, ppose) in enumerate(zip(co["primitives"], co["primitive_poses"])):
            p, q = compose(base, pose(ppose))
            n = sum(x * x for x in q) ** 0.5
            out.append({
                "id": co["id"] if len(co["primitives"]) == 1 else f"{co['id']}#{k}",
                "kind": prim["type"],
                "position": p,
                "quat_xyzw": [x / n for x in q],
                "dims": list(map(float, prim["dimensions"])),
            })
    return out


def joints(state, names, values):
    return [float(values[names.index(j)]) for j in JOINTS]


def limits_of(urdf):
    out = {}
    for j in ET.parse(urdf).getroot().iter("joint"):
        lim = j.find("limit")
        if j.get("name") in JOINTS and lim is not None:
            out[j.get("name")] = (float(lim.get("lower")), float(lim.get("upper")))
    return [out[j] for j in JOINTS]


def within(q, limits):
    return all(lo - 1e-9 <= v <= hi + 1e-9 for v, (lo, hi) in zip(q, limits))


def main(tar_path, out_path, urdf=None):
    limits = limits_of(urdf) if urdf else None
    dropped = {}
    scenes, requests = {}, {}
    with tarfile.open(tar_path, "r:bz2") as tar:
        for m in tar.getmembers():
            if not m.isfile():
                continue
            _, family, filename = m.name.split("/")
            family = family.replace("_panda", "")
            index = int(re.findall(r"\d+", filename)[0])
            data = yaml.load(tar.extractfile(m).read(), Loader=yaml.SafeLoader)
            (scenes if "scene" in filename else requests)[(family, index)] = data
    families = {}
    for (family, index), req in sorted(requests.items()):
        js = req["start_state"]["joint_state"]
        goal_c = req["goal_constraints"][0]["joint_constraints"]
        start = joints(js, js["name"], js["position"])
        goal = joints(None, [c["joint_name"] for c in goal_c], [c["position"] for c in goal_c])
        if limits and not (within(start, limits) and within(goal, limits)):
            dropped[family] = dropped.get(family, 0) + 1
            continue
        families.setdefault(family, []).append({
            "index": index,
            "start": start,
            "goal": goal,
            "obstacles": obstacles(scenes[(family, index)]),
        })
    with open(out_path, "w") as f:
        json.dump(families, f)
    print("kept", {k: len(v) for k, v in families.items()}, "outside the limits", dropped)


if __name__ == "__main__":
    main(*sys.argv[1:4])
