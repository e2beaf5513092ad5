"""The changelog and the manifest agree: the newest release in CHANGELOG.md is the manifest's version, every
release heading is a semantic version with a date, newest first, and the manifest names no placeholder."""

import datetime
import os
import re
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

HEADING = re.compile(r"^## (\d+)\.(\d+)\.(\d+) — (\d{4}-\d{2}-\d{2})$")


def _releases():
    with open(os.path.join(ROOT, "CHANGELOG.md"), encoding="utf-8") as handle:
        lines = handle.read().splitlines()
    headings = [line for line in lines if line.startswith("## ")]
    assert headings and headings[0] == "## Unreleased", headings[:1]
    releases = []
    for line in headings[1:]:
        match = HEADING.match(line)
        assert match, f"a release heading is '## MAJOR.MINOR.PATCH — YYYY-MM-DD', found {line!r}"
        datetime.date.fromisoformat(match.group(4))
        releases.append((tuple(int(n) for n in match.groups()[:3]), match.group(4)))
    return releases


def _manifest():
    with open(os.path.join(ROOT, "blender_manifest.toml"), "rb") as handle:
        return tomllib.load(handle)


def test_the_newest_release_is_the_manifests_version():
    releases = _releases()
    assert releases, "CHANGELOG.md lists no release"
    newest = ".".join(str(n) for n in releases[0][0])
    assert newest == _manifest()["version"]


def test_releases_are_newest_first():
    releases = _releases()
    assert [r[0] for r in releases] == sorted((r[0] for r in releases), reverse=True)
    assert [r[1] for r in releases] == sorted((r[1] for r in releases), reverse=True)


def test_the_manifest_names_no_placeholder():
    manifest = _manifest()
    for key in ("website", "maintainer", "tagline"):
        assert "example." not in str(manifest.get(key, "")), f"{key}: {manifest[key]!r}"
