"""A Mitsuba scene XML read as Mitsuba reads it (includes, <default> parameters) and its first sensor."""
from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from denoisebench.core.errors import InputError

# Mitsuba's limit on nested <include> directives (MI_XML_INCLUDE_MAX_RECURSION).
MAX_INCLUDE_DEPTH = 15


def _parse_xml(path: Path):
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as e:
        raise InputError(f"{path}: malformed XML ({e})") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror})") from None


class _XmlScene:
    """A scene XML as Mitsuba reads it: <include>s inlined and $parameters from <default>s substituted.

    Like Mitsuba's parser (src/core/xml.cpp): nodes are visited in document order; a <default>
    defines a parameter unless it is already defined; `$name` in any attribute is replaced,
    longest names first, and an undefined one is an error; relative file names (includes,
    meshes, textures) resolve against the main file's folder, after any <path> folders.
    `files` lists every file the scene opens, the XML itself and its includes first.
    """

    def __init__(self, path: Path):
        self.path = path
        self.params: dict[str, str] = {}
        self.search: list[Path] = [path.parent]
        self.files: list[Path] = [path]
        self.root = _parse_xml(path)
        self._expand(self.root, path, 0)

    def resolve(self, name: str) -> Path:
        p = Path(name)
        if p.is_absolute():
            return p
        for d in self.search:
            if (d / p).exists():
                return d / p
        return self.search[-1] / p

    def _substitute(self, el, where: Path) -> None:
        for k, v in el.attrib.items():
            if "$" not in v:
                continue
            for name in sorted(self.params, key=len, reverse=True):
                v = v.replace("$" + name, self.params[name])
            if "$" in v:
                raise InputError(f"{where}: undefined parameter in {el.tag} {k}={el.attrib[k]!r} (no <default> for it)")
            el.attrib[k] = v

    def _expand(self, parent, where: Path, depth: int) -> None:
        children = list(parent)
        for child in children:
            if not isinstance(child.tag, str):
                continue  # comments, processing instructions
            self._substitute(child, where)
            if child.tag == "default":
                name = child.get("name", "")
                if not name:
                    raise InputError(f"{where}: <default> needs a non-empty name")
                self.params.setdefault(name, child.get("value", ""))
            elif child.tag == "path" and parent is self.root:
                d = Path(child.get("value", ""))
                d = d if d.is_absolute() else where.parent / d
                if not d.is_dir():
                    raise InputError(f"{where}: <path> folder not found: {d}")
                self.search.insert(0, d)
            elif child.tag == "include":
                inc = self.resolve(child.get("filename", ""))
                if not inc.is_file():
                    raise InputError(f"{where}: included file not found: {inc}")
                if depth + 1 > MAX_INCLUDE_DEPTH:
                    raise InputError(f"{where}: more than {MAX_INCLUDE_DEPTH} nested <include>s")
                self.files.append(inc)
                sub = _parse_xml(inc)
                # An included <scene> contributes its children; any other root element is itself inlined.
                holder = ET.Element("scene")
                holder.extend(list(sub) if sub.tag == "scene" else [sub])
                self._expand(holder, inc, depth + 1)
                pos = list(parent).index(child)
                parent.remove(child)
                for j, el in enumerate(list(holder)):
                    parent.insert(pos + j, el)
                continue
            self._expand(child, where, depth)

    def referenced(self) -> list[Path]:
        """Files the scene's objects load (`filename` strings and spectrum files), resolved."""
        out = []
        for el in self.root.iter():
            if el.tag == "string" and el.get("name") == "filename" and el.get("value"):
                out.append(self.resolve(el.get("value")))
            elif el.tag == "spectrum" and el.get("filename"):
                out.append(self.resolve(el.get("filename")))
        return out


def _float_of(el, name: str):
    for f in el.findall("float"):
        if f.get("name") == name:
            try:
                v = float(f.get("value"))
            except (TypeError, ValueError):
                return None
            return v if math.isfinite(v) else None
    return None


def _xml_sensor(root, path: Path):
    """(fov, fov_axis, [origin, target, up] or None, (near, far) or None) of the XML's first sensor."""
    s = root.find("sensor")
    if s is None:
        return None, None, None, None
    fov = _float_of(s, "fov")
    axis = None
    for st in s.findall("string"):
        if st.get("name") == "fov_axis":
            axis = st.get("value")
    look = None
    tw = s.find("transform")
    if tw is not None and tw.find("lookat") is not None:
        la = tw.find("lookat")
        try:
            look = [np.array([float(v) for v in la.get(k, d).replace(",", " ").split()])
                    for k, d in (("origin", "0 0 0"), ("target", "0 0 1"), ("up", "0 1 0"))]
        except ValueError:
            look = None
    near, far = _float_of(s, "near_clip"), _float_of(s, "far_clip")
    clip = None
    if near is not None or far is not None:
        # Mitsuba's perspective defaults for the one not given.
        clip = (near if near is not None else 1e-2, far if far is not None else 1e4)
        if not 0 < clip[0] < clip[1]:
            raise InputError(f"{path}: sensor clip planes must satisfy 0 < near_clip < far_clip, got {clip}")
    return fov, axis, look, clip


def withhold_content(message: str, xml_path: Path) -> str:
    """A Mitsuba loading error with every quoted text that is not in the scene's XML files replaced:
    Mitsuba quotes the names it read from the XML (plugin types, ids, file names), and what else it
    quotes was read from a referenced file, which the message must not print (a mesh path can name
    any file on the machine)."""
    try:
        scene = _XmlScene(Path(xml_path))
        known = " ".join(f.read_text(errors="replace") for f in scene.files
                         if f.suffix.lower() == ".xml" and f.is_file())
        known += " " + " ".join(f.name for f in scene.files)
    except Exception:  # an XML Mitsuba could not parse either: withhold every quoted text
        known = ""

    def keep(m: re.Match) -> str:
        return m.group(0) if m.group(1) and m.group(1) in known else '"(file content withheld)"'

    return re.sub(r'"([^"]*)"', keep, message)
