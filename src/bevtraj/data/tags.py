"""Scenario tags (``SCENE_TAGS``: rain, night, construction, heavy_traffic) from scene metadata.

nuScenes describes every scene in free text (``scene.json`` ``description``, e.g. "Night, rain,
parked cars, peds crossing"); the paper's Table IV slices its validation set by these conditions.
The rules here are whole-word, case-insensitive keyword matches:

* ``rain``: a word starting with "rain" (rain, raining, rainy; "after rain" included: wet roads);
* ``night``: a word starting with "night";
* ``construction``: a word starting with "construction";
* ``heavy_traffic``: "heavy traffic", "dense traffic", "traffic jam", "congested" / "congestion",
  "busy" (busy road / intersection) or "many cars" / "many vehicles".

ScenarioNet scenarios carry the same tags when their metadata has them: an explicit list under
``tags`` or ``scenario_tags`` (only the names of ``SCENE_TAGS`` are kept) and / or a nuScenes-style
``description`` string. The embedded world sets its tags itself (its conditions are generated).
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from bevtraj.conventions import SCENE_TAGS

TAG_PATTERNS: dict[str, re.Pattern[str]] = {
    "rain": re.compile(r"\brain", re.IGNORECASE),
    "night": re.compile(r"\bnight", re.IGNORECASE),
    "construction": re.compile(r"\bconstruction", re.IGNORECASE),
    "heavy_traffic": re.compile(
        r"\b(?:heavy traffic|dense traffic|traffic jam|congest\w*|busy|many (?:cars|vehicles))\b",
        re.IGNORECASE,
    ),
}
"""One pattern per tag of ``SCENE_TAGS`` (see the module docstring)."""

METADATA_TAG_KEYS: tuple[str, ...] = ("tags", "scenario_tags")
"""ScenarioNet metadata keys that may hold an explicit list of tags."""


def description_tags(text: str) -> frozenset[str]:
    """The tags a free-text scene description mentions.

    Args:
        text: e.g. a nuScenes scene description.

    Returns:
        The matching tags of ``SCENE_TAGS``.
    """
    return frozenset(tag for tag, pattern in TAG_PATTERNS.items() if pattern.search(str(text)))


def metadata_tags(meta: Mapping[str, Any]) -> frozenset[str]:
    """Tags of a ScenarioNet scenario's metadata (explicit lists and the description; see above).

    Args:
        meta: The scenario's ``metadata`` dict.

    Returns:
        The tags of ``SCENE_TAGS`` it carries (empty when it has none).
    """
    found: set[str] = set()
    for key in METADATA_TAG_KEYS:
        value = meta.get(key)
        if isinstance(value, str):
            value = [value]
        if isinstance(value, list | tuple | set | frozenset):
            found |= {str(v).strip().lower() for v in value} & set(SCENE_TAGS)
    description = meta.get("description")
    if isinstance(description, str):
        found |= description_tags(description)
    return frozenset(found)
