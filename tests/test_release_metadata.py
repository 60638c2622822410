"""Release metadata agrees with itself: CITATION.cff is valid CFF 1.2.0 (a schema check of
the fields it may hold), and its version, license and date match pyproject.toml and the
newest CHANGELOG.md release."""

import datetime as dt
import re
import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]

#: CFF 1.2.0's top-level keys (the schema allows no others) and the required ones.
CFF_KEYS = {"abstract", "authors", "cff-version", "commit", "contact", "date-released", "doi",
            "identifiers", "keywords", "license", "license-url", "message",
            "preferred-citation", "references", "repository", "repository-artifact",
            "repository-code", "title", "type", "url", "version"}
CFF_REQUIRED = {"authors", "cff-version", "message", "title"}
REFERENCE_REQUIRED = {"authors", "title", "type"}
IDENTIFIER_TYPES = {"doi", "url", "swh", "other"}


def pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def citation() -> dict:
    return yaml.safe_load((ROOT / "CITATION.cff").read_text(encoding="utf-8"))


def check_person_list(people, where):
    assert isinstance(people, list) and people, f"{where}: authors must be a non-empty list"
    for p in people:
        assert isinstance(p, dict), where
        assert p.get("name") or p.get("family-names"), f"{where}: {p} has no name"
        for k, v in p.items():
            assert isinstance(v, str) and v.strip(), f"{where}: {k} of {p} must be text"


def test_citation_cff_is_valid_cff_1_2():
    c = citation()
    assert CFF_REQUIRED <= set(c), CFF_REQUIRED - set(c)
    assert set(c) <= CFF_KEYS, f"not CFF 1.2.0 keys: {set(c) - CFF_KEYS}"
    assert c["cff-version"] == "1.2.0"
    assert c.get("type", "software") in ("software", "dataset")
    assert isinstance(c["message"], str) and isinstance(c["title"], str)
    check_person_list(c["authors"], "CITATION.cff")
    assert isinstance(c["date-released"], dt.date)  # YAML date, as the schema wants
    ref = c["preferred-citation"]
    assert REFERENCE_REQUIRED <= set(ref), REFERENCE_REQUIRED - set(ref)
    check_person_list(ref["authors"], "preferred-citation")
    for ident in ref.get("identifiers", []) + c.get("identifiers", []):
        assert ident["type"] in IDENTIFIER_TYPES and ident["value"], ident
    for key in ("url", "repository-code"):
        for d in (c, ref):
            if key in d:
                assert re.match(r"^(https|http|ftp|sftp)://", d[key]), d[key]


def test_one_version_license_and_date_everywhere():
    p, c = pyproject(), citation()
    assert str(c["version"]) == p["version"]
    # SPDX expression (PEP 639), and then no License :: classifier
    assert p["license"] == c["license"] == "MIT"
    assert not [k for k in p["classifiers"] if k.startswith("License ::")]
    assert (ROOT / p["license-files"][0]).is_file()
    text = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in text
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+[^\]]*)\] - (\d{4}-\d{2}-\d{2})$", text, re.M)
    assert releases, "CHANGELOG.md has no '## [x.y.z] - YYYY-MM-DD' release"
    version, date = releases[0]
    assert version == p["version"] and date == c["date-released"].isoformat()


def test_project_metadata_a_registry_page_needs():
    p = pyproject()
    assert p["keywords"] and p["classifiers"] and p["urls"]
    assert all(re.match(r"^https://", u) for u in p["urls"].values())
    assert p["readme"] == "README.md" and p["requires-python"]
