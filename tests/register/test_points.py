"""Point files: CSV (with a BOM, extra columns) and GeoJSON as QuPath writes it, read and written
back in the same layout (property-based round trips), and one clear error per bad file."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from register.errors import RegisterError
from register.io import read_points as io_read_points
from register.points import (
    GEOMETRY_DEPTH,
    CsvPoints,
    GeoJsonPoints,
    read_point_file,
    read_points,
    write_points,
)

coordinate = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
position = st.tuples(coordinate, coordinate).map(list)
SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _nested(depth: int) -> st.SearchStrategy:
    if depth == 0:
        return position
    return st.lists(_nested(depth - 1), min_size=1, max_size=4)


geometry = st.sampled_from(sorted(GEOMETRY_DEPTH)).flatmap(
    lambda kind: _nested(GEOMETRY_DEPTH[kind]).map(lambda c: {"type": kind, "coordinates": c})
)
feature = st.builds(
    lambda g, name, n: {
        "type": "Feature",
        "id": name,
        "geometry": g,
        "properties": {"objectType": "annotation", "name": name, "measurements": {"area": n}},
    },
    geometry,
    st.text(max_size=8),
    st.integers(0, 10**6),
)
document = st.one_of(
    geometry,
    feature,
    st.lists(feature, min_size=1, max_size=4),
    st.lists(feature, min_size=1, max_size=4).map(lambda f: {"type": "FeatureCollection", "features": f}),
)


def positions(node) -> list[list[float]]:
    """Every position of a plain GeoJSON document, in order (an independent walk for the tests)."""
    if isinstance(node, list):
        if node and isinstance(node[0], (int, float)):
            return [node]
        return [p for item in node for p in positions(item)]
    if node.get("type") == "FeatureCollection":
        return positions(node["features"])
    if node.get("type") == "Feature":
        return positions(node["geometry"]) + (
            positions(node["nucleusGeometry"]) if "nucleusGeometry" in node else []
        )
    return positions(node["coordinates"])


# ------------------------------------------------------------------ CSV


@SETTINGS
@given(st.lists(position, min_size=1, max_size=30), st.booleans())
def test_csv_round_trips_exactly(tmp_path, xy, bom):
    path = tmp_path / "p.csv"
    write_points(path, np.array(xy))
    if bom:
        path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    np.testing.assert_array_equal(read_points(path), np.array(xy, np.float64))


@SETTINGS
@given(st.lists(position, min_size=1, max_size=20))
def test_csv_keeps_its_other_columns(tmp_path, xy):
    path = tmp_path / "in.csv"
    rows = "".join(f"{i},p{i},{x!r},{y!r},é\n" for i, (x, y) in enumerate(xy))
    path.write_text("id,name,X,Y,note\n" + rows, encoding="utf-8")
    points = read_point_file(path)
    np.testing.assert_array_equal(points.xy, xy)
    moved = points.with_xy(points.xy * 2 + 1)
    moved.write(tmp_path / "out.csv")
    back = CsvPoints.read(tmp_path / "out.csv")
    assert back.fields == ("id", "name", "X", "Y", "note")
    assert [r[:2] + r[4:] for r in back.rows] == [(str(i), f"p{i}", "é") for i in range(len(xy))]
    np.testing.assert_allclose(back.xy, np.array(xy) * 2 + 1, rtol=1e-15)


def test_register_io_still_reads_points(tmp_path):
    (tmp_path / "p.csv").write_bytes(b"\xef\xbb\xbfx,y\n1,2\n\n3.5,4\n")
    np.testing.assert_array_equal(io_read_points(tmp_path / "p.csv"), [[1, 2], [3.5, 4]])


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"x;y\n1;2\n", "must name the columns x and y"),
        (b"x,y\n1,2\n1,z\n", "line 3: x='1', y='z' are not numbers"),
        (b"x,y,z\n1\n", "line 2"),
        (b"x,y\n1,inf\n", "non-finite"),
        (b"x,y\n", "no points"),
        ("x,y,name\n1,2,caf\xe9\n".encode("latin-1"), "not UTF-8 text; save it as UTF-8 CSV"),
    ],
)
def test_a_bad_csv_gives_one_error_naming_it(tmp_path, content, message):
    path = tmp_path / "bad.csv"
    path.write_bytes(content)
    with pytest.raises(RegisterError, match=message) as info:
        read_point_file(path)
    assert str(path) in str(info.value)


# ------------------------------------------------------------------ GeoJSON


@SETTINGS
@given(document)
def test_geojson_round_trips_with_its_structure_and_properties(tmp_path, doc):
    path = tmp_path / "in.geojson"
    path.write_text(json.dumps(doc))
    points = read_point_file(path)
    assert isinstance(points, GeoJsonPoints)
    np.testing.assert_array_equal(points.xy, positions(doc))
    points.with_xy(points.xy).write(tmp_path / "same.geojson")
    assert json.loads((tmp_path / "same.geojson").read_text()) == doc  # 1 == 1.0 in Python
    moved = points.with_xy(points.xy * 0.5 - 3)
    moved.write(tmp_path / "out.geojson")
    out = json.loads((tmp_path / "out.geojson").read_text())
    np.testing.assert_allclose(positions(out), np.array(positions(doc)) * 0.5 - 3, rtol=1e-15)
    assert json.dumps(doc).count('"type"') == json.dumps(out).count('"type"')
    if isinstance(doc, dict) and doc.get("type") == "Feature":
        assert out["properties"] == doc["properties"] and out["id"] == doc["id"]
    assert points.document == doc  # the original is not modified


def test_qupath_cells_keep_z_and_move_their_nuclei_and_bbox(tmp_path):
    cell = {
        "type": "Feature",
        "id": "c1",
        "geometry": {"type": "Polygon", "coordinates": [[[0, 0, 7], [10, 0, 7], [10, 10, 7], [0, 0, 7]]]},
        "nucleusGeometry": {"type": "Polygon", "coordinates": [[[2, 2], [4, 2], [4, 4], [2, 2]]]},
        "bbox": [0, 0, 10, 10],
        "properties": {"objectType": "cell", "classification": {"name": "Tumor", "color": [200, 0, 0]}},
    }
    path = tmp_path / "cells.json"
    path.write_text(json.dumps([cell]))
    points = read_point_file(path)
    assert len(points.xy) == 8
    out = json.loads(points.with_xy(points.xy + np.array([100, 200])).text())[0]
    assert out["geometry"]["coordinates"][0][1] == [110, 200, 7]
    assert out["nucleusGeometry"]["coordinates"][0][0] == [102, 202]
    assert out["bbox"] == [100, 200, 110, 210] and out["properties"] == cell["properties"]


def test_a_point_that_cannot_be_mapped_is_refused():
    points = GeoJsonPoints.from_document({"type": "MultiPoint", "coordinates": [[1, 2], [3, 4]]})
    with pytest.raises(RegisterError, match=r"1 points could not be mapped \(number 2"):
        points.with_xy(np.array([[1.0, 2.0], [np.nan, np.nan]]))
    with pytest.raises(RegisterError, match="3 points given for a file of 2"):
        points.with_xy(np.zeros((3, 2)))


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b'{"type": "Feature",', "not JSON"),
        (b"\xff\xfe{}", "not UTF-8 text; save it as UTF-8 GeoJSON"),
        (b'{"type": "Circle", "coordinates": [1, 2]}', "type='Circle' is not GeoJSON"),
        (b'{"type": "Point"}', "a Point without coordinates"),
        (b'{"type": "Point", "coordinates": ["a", 2]}', "positions must be lists"),
        (b'{"type": "LineString", "coordinates": [[1, 2], [3]]}', "positions must be lists"),
        (b'{"type": "Polygon", "coordinates": [1, 2]}', "positions must be lists"),
        (b'{"type": "FeatureCollection", "features": {}}', "without a list of features"),
        (b'{"type": "FeatureCollection", "features": []}', "no positions"),
        (b"[1, 2]", "not a GeoJSON object"),
    ],
)
def test_a_bad_geojson_gives_one_error_naming_it(tmp_path, content, message):
    path = tmp_path / "bad.geojson"
    path.write_bytes(content)
    with pytest.raises(RegisterError, match=message) as info:
        read_point_file(path)
    assert str(path) in str(info.value)


def test_formats_by_suffix(tmp_path):
    with pytest.raises(RegisterError, match=r"\.csv, \.geojson, \.json"):
        read_point_file(tmp_path / "p.txt")
    points = GeoJsonPoints.from_document({"type": "Point", "coordinates": [1, 2]})
    with pytest.raises(
        RegisterError, match=r"the points are GeoJSON; give the output one of the suffixes \.geojson"
    ):
        points.write(tmp_path / "p.csv")
    with pytest.raises(RegisterError, match="not found"):
        read_point_file(tmp_path / "missing.geojson")


def test_geojson_nested_too_deeply_is_one_error_naming_the_file(tmp_path):
    path = tmp_path / "deep.geojson"
    coordinates = "[" * 5000 + "]" * 5000  # Python's parser raised RecursionError, a traceback
    path.write_text('{"type": "Feature", "geometry": {"type": "Point", "coordinates": ' + coordinates + "}}")
    with pytest.raises(RegisterError, match=r"deep\.geojson: nested too deeply to be read"):
        read_point_file(path)
