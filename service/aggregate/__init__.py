"""``occupancy aggregate``: totals per named group of cameras from the counts on a Zenoh mesh.

- :mod:`service.aggregate.config` - the YAML file (pydantic, unknown keys refused).
- :mod:`service.aggregate.totals` - the arithmetic: latest count per camera, staleness, overlaps.
- :mod:`service.aggregate.service` - ``Aggregator``: subscribes, computes, publishes, answers queries.
- :mod:`service.aggregate.http` - the small HTTP endpoint (FastAPI + uvicorn in a thread).
"""
