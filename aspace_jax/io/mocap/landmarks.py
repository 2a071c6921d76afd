"""Anatomical landmarks by name: one vocabulary for the label styles labs write.

A lab names the marker on the left anterior superior iliac spine ``LASI`` (Plug-in
Gait), ``L.ASIS`` (OpenSim), ``L_ASIS``, ``LeftASIS``, ``ASIS_L`` or ``Sub01:LASI``;
the lateral femoral epicondyle ``LKNE``, ``L.Knee``, ``L.Knee.Lat``, ``LLEPI`` or
``l_knee``.  `landmark` reads such a label as one canonical name: the side letter
(``L``, ``R`` or none) and the landmark's code, spelt as Plug-in Gait spells it
(``LASI``, ``LKNE``, ``SACR``, ``C7``), so a marker set written in one style finds its
markers in a file written in another (`marker_set.in_set_names`).

How a label is read:

1. split into words at dots, underscores, dashes, spaces and lower-to-upper case
   changes (``LeftKnee`` -> left, knee), lower case;
2. a first or last word ``l``/``left``/``lt`` or ``r``/``right``/``rt`` is the side;
3. a word ``lat``/``lateral``/``med``/``medial`` (``rad``/``radial``, ``uln``/``ulnar``
   at the wrist) qualifies the landmark (``Knee.Med``: the medial epicondyle);
4. the rest, joined, is looked up in `ALIASES`; when it is not a name and no side word
   was given, a first letter ``l``/``r`` followed by a name is the side (``LLEPI``: the
   left ``LEPI``, ``RSH``: the right shoulder).

A label the vocabulary does not know (cluster markers such as ``R.TH1``, numbered or
technical markers) reads as None and is only ever matched by its exact spelling.
"""

from __future__ import annotations

import re

#: landmark code -> (what it is, its names: lower case, words joined without separators)
LANDMARKS = {
    # Vicon's 41-marker set (CMU, HDM05) puts its front and back waist markers (FWT,
    # BWT) over the iliac spines: close enough for a hip regression, not exact
    "ASI": ("anterior superior iliac spine", ("asi", "asis", "ias", "antsupiliacspine", "fwt")),
    "PSI": ("posterior superior iliac spine", ("psi", "psis", "ips", "postsupiliacspine", "bwt")),
    "SACR": ("sacrum", ("sacr", "sacrum", "sacral", "vsacral", "vsac", "sac")),
    "THI": ("thigh wand", ("thi", "thigh", "thighwand")),
    "KNE": ("lateral femoral epicondyle", ("kne", "knee", "lepi", "latepi", "lfe", "fle", "lfc", "kneelat")),
    "KNM": ("medial femoral epicondyle", ("knm", "kneemed", "mepi", "medepi", "mfe", "fme", "mfc", "mknee")),
    "TIB": ("tibia wand", ("tib", "tibia", "tibiawand", "shankwand", "shn")),
    "ANK": ("lateral malleolus", ("ank", "ankle", "mal", "lmal", "latmal", "malleolus", "lm", "fal", "anklelat")),
    "MED": ("medial malleolus", ("med", "mmal", "medmal", "mm", "tam", "mankle", "anklemed", "malleolusmed")),
    "HEE": ("heel (calcaneus)", ("hee", "heel", "cal", "calc", "fcc", "calcaneus")),
    "TOE": ("toe (second metatarsal head or toe tip)", ("toe", "toetip", "mt2", "met2", "fm2", "toes")),
    "MT1": ("first metatarsal head", ("mt1", "met1", "p1mt", "fm1", "mh1", "1meta", "meta1", "1mt")),
    "MT5": ("fifth metatarsal head", ("mt5", "met5", "p5mt", "fm5", "mh5", "5meta", "meta5", "5mt", "vmt")),
    "SHO": ("acromion", ("sho", "shoulder", "acromion", "acromium", "acr", "sh", "sae")),
    "ELB": ("lateral humeral epicondyle", ("elb", "elbow", "el", "lhe", "lel", "elbowlat", "latelb")),
    "ELM": ("medial humeral epicondyle", ("elm", "melb", "mhe", "mel", "melbow", "elbowmed", "medelb")),
    "WRA": ("radial styloid (wrist, thumb side)", ("wra", "rs", "rsp", "radstyl", "radialstyloid", "wristlat")),
    "WRB": ("ulnar styloid (wrist, little-finger side)", ("wrb", "us", "usp", "ulnstyl", "ulnarstyloid", "wristmed")),
    "WRI": ("wrist (one marker)", ("wri", "wr", "wrist", "wrs")),
    "FHD": ("front of the head", ("fhd", "forehead", "headfront", "fronthead", "headf")),
    "BHD": ("back of the head", ("bhd", "backhead", "headback", "headb")),
    "HEAD": ("top of the head", ("head", "tophead", "headtop", "vertex", "hd")),
    # joint centres a lab's own software wrote as markers (OpenSim, AddBiomechanics)
    "HJC": ("hip joint centre", ("hjc", "hipjc", "hipjointcentre", "hipjointcenter")),
    "KJC": ("knee joint centre", ("kjc", "kneejc", "kneejointcentre", "kneejointcenter")),
    "AJC": ("ankle joint centre", ("ajc", "anklejc", "anklejointcentre", "anklejointcenter")),
    "SJC": ("shoulder joint centre", ("sjc", "shoulderjc", "shoulderjointcentre", "shoulderjointcenter")),
    "EJC": ("elbow joint centre", ("ejc", "elbowjc", "elbowjointcentre", "elbowjointcenter")),
    "WJC": ("wrist joint centre", ("wjc", "wristjc", "wristjointcentre", "wristjointcenter")),
    "C7": ("seventh cervical vertebra", ("c7", "cv7")),
    "T10": ("tenth thoracic vertebra", ("t10", "tv10")),
    "CLAV": ("jugular notch (clavicles)", ("clav", "ij", "jugularnotch", "jn", "clavicle", "sjn", "man", "manubrium")),
    "STRN": ("xiphoid process (sternum)", ("strn", "px", "sternum", "xiphoid", "sxs")),
}

#: name -> landmark code
ALIASES = {name: code for code, (_, names) in LANDMARKS.items() for name in names}

#: (landmark code, qualifier) -> the qualified landmark: ``Knee.Med`` is the medial epicondyle
QUALIFIED = {
    ("KNE", "med"): "KNM",
    ("KNE", "lat"): "KNE",
    ("ANK", "med"): "MED",
    ("ANK", "lat"): "ANK",
    ("ELB", "med"): "ELM",
    ("ELB", "lat"): "ELB",
    ("WRI", "lat"): "WRA",
    ("WRI", "med"): "WRB",
}

_SIDES = {"l": "L", "left": "L", "lt": "L", "r": "R", "right": "R", "rt": "R"}
_QUALIFIERS = {"lat": "lat", "lateral": "lat", "med": "med", "medial": "med"}
# at the wrist the forearm's own words: radial is lateral, ulnar medial (anatomical pose)
_QUALIFIERS.update({"rad": "lat", "radial": "lat", "radius": "lat", "uln": "med", "ulnar": "med", "ulna": "med"})


def words(label: str) -> list[str]:
    """A label's words, lower case: split at non-alphanumerics and at lower-to-upper case
    changes (``"L.Knee_Lat"`` -> ``["l", "knee", "lat"]``, ``"LeftKnee"`` -> ``["left",
    "knee"]``); a subject prefix (``"Sub01:LASI"``) is dropped."""
    label = label.rsplit(":", 1)[-1]
    split = re.sub(r"([a-z0-9])([A-Z])", r"\1 \2", label)
    return [w for w in re.split(r"[^a-z0-9]+", split.lower()) if w]


def _qualified(code: str | None, qualifier: str | None) -> str | None:
    if code is None or qualifier is None:
        return code
    return QUALIFIED.get((code, qualifier))


def landmark(label: str) -> str | None:
    """The canonical name of a marker label: side letter + landmark code as Plug-in Gait
    spells it (``"L.Knee"`` -> ``"LKNE"``, ``"R_Acromion"`` -> ``"RSHO"``,
    ``"V.Sacral"`` -> ``"SACR"``), or None when the vocabulary does not know it (module
    docstring for the reading rules)."""
    side, ws = sided(label)
    qualifier = None
    for i in (len(ws) - 1, 0):
        if len(ws) > 1 and ws[i] in _QUALIFIERS:
            qualifier = _QUALIFIERS[ws.pop(i)]
            break
    word = "".join(ws)
    if not word:
        return None
    code = None
    if not side and word[0] in "lr" and word[1:] in ALIASES:
        # LLEPI, RSH: a side letter glued to a name; tried first, since a name may itself
        # start with an l (lmal: l + mal reads as the same landmark)
        side, code = word[0].upper(), ALIASES[word[1:]]
    elif word in ALIASES:
        code = ALIASES[word]
    code = _qualified(code, qualifier)
    return None if code is None else side + code


def sided(label: str) -> tuple[str, list[str]]:
    """(side letter 'L', 'R' or '', the other words) of a label whose first or last
    word is a side (``"Shank_Upper_R"`` -> ``("R", ["shank", "upper"])``); a side
    letter glued to a word is not split here."""
    ws = words(label)
    if len(ws) > 1 and ws[0] in _SIDES:
        return _SIDES[ws[0]], ws[1:]
    if len(ws) > 1 and ws[-1] in _SIDES:
        return _SIDES[ws[-1]], ws[:-1]
    return "", ws


def key(label: str) -> str:
    """What two labels must share to name the same marker: the `landmark` when the
    vocabulary knows the label, else its spelling with case, separators and the side's
    style ignored (``"r_sh2"`` and ``"R.SH2"`` -> ``"R~sh2"``): a cluster's technical
    markers keep their lab's numbering, only the writing differs."""
    found = landmark(label)
    if found is not None:
        return found
    side, ws = sided(label)
    return side + "~" + "".join(ws)
