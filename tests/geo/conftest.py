import json

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.geo import load_field

# a ~0.5 ha quadrilateral near Toulouse (UTM 31N), lon, lat as RFC 7946 wants
RING = [[1.4500, 43.6000], [1.4510, 43.6003], [1.4507, 43.6008], [1.4497, 43.6005], [1.4500, 43.6000]]
HOME_ALT = 152.5


def write_json(path, obj):
    path.write_text(json.dumps(obj))
    return path


@pytest.fixture(scope="module")
def small_field(tmp_path_factory):
    """The field, a posterior with a few observed plots, a launch plot and a short route."""
    d = tmp_path_factory.mktemp("field")
    f = load_field(write_json(d / "field.geojson", {"type": "Polygon", "coordinates": [RING]}))
    model = fs.mrf.m1(f.grid, mask=f.mask)
    truth = model.sample(1, seed=2)[0].ravel()
    inside = np.flatnonzero(f.mask)
    route = [int(p) for p in inside[[5, 40, 80, 20]]]
    post = model.posterior({p: int(truth[p]) for p in route})
    return f, post, int(inside[0]), route
