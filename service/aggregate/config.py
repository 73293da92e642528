"""The aggregator's configuration file. Unknown keys are refused; every field is documented.

```yaml
zenoh: {mode: client, connect: [tcp/router:7447], key_prefix: occupancy}
stale_after_s: 15
http: {host: 127.0.0.1, port: 8090}
groups:
  floor1:
    cameras: [lobby, corridor, kitchen]
    overlaps:
      - cameras: [corridor, kitchen]   # both see the same doorway area, nothing excludes it
        combine: max
```
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from service.config.load import parse_yaml_model, read_config_text
from service.config.model import CAMERA_ID, HostPatterns, Origins, ZenohConfig, ZenohTls


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class AggregateZenoh(Section):
    """How the aggregator joins the Zenoh mesh (normally as a client of the site's router)."""

    mode: Literal["peer", "client", "router"] = Field("client", description="Zenoh session mode.")
    connect: list[str] = Field(
        default_factory=list, description="Endpoints to connect to, e.g. tcp/router:7447."
    )
    listen: list[str] = Field(
        default_factory=list,
        description="Endpoints to listen on (peer/router); empty: loopback only, as for the daemon.",
    )
    scouting: bool = Field(False, description="Multicast scouting (off: only the endpoints above).")
    key_prefix: str = Field("occupancy", description="The daemons' key prefix: {prefix}/{camera}/count.")
    tls: ZenohTls | None = Field(None, description="Certificates for tls/ endpoints, as the daemon's.")
    config_file: Path | None = Field(
        None, description="A zenoh JSON5 configuration file the settings above are applied over."
    )

    def session(self) -> ZenohConfig:
        """The same settings as a daemon's ``ZenohConfig`` (it validates the prefix)."""
        return ZenohConfig(**dict(self), publish_video=False)  # every field here is one of its

    @model_validator(mode="after")
    def _check(self) -> AggregateZenoh:
        self.session()
        return self


class AggregateHttp(Section):
    """The HTTP endpoint: GET /api/v1/totals and /api/v1/totals/{group}."""

    enabled: bool = Field(True, description="Serve HTTP.")
    host: str = Field("127.0.0.1", description="Address to bind; 0.0.0.0 for every interface.")
    port: int = Field(8090, ge=0, le=65535, description="TCP port; 0 picks a free one.")
    allowed_hosts: HostPatterns = Field(
        default_factory=list,
        description="Host header names accepted besides localhost, 127.0.0.1, [::1] and the bound "
        "address (any IP address when bound to 0.0.0.0 or ::); '*' accepts any (as the daemon's http).",
    )
    allowed_origins: Origins = Field(
        default_factory=list,
        description="Browser origins allowed on state-changing requests besides same-origin pages.",
    )


class Overlap(Section):
    """Cameras of one group whose views overlap, and how their counts are combined."""

    cameras: list[str] = Field(min_length=2, description="Two or more cameras of the group.")
    combine: Literal["max", "roi"] = Field(
        "max",
        description="max: the views overlap fully and nothing excludes the shared area, the set "
        "counts max(counts) (a person seen by both is counted once; a lower bound if the views only "
        "partly overlap). roi: the shared area is excluded from all but one camera's region of "
        "interest on the daemons, the counts are disjoint and summed.",
    )


class Group(Section):
    """A named group of cameras (a zone, a floor, a building)."""

    cameras: list[str] = Field(min_length=1, description="Camera ids (unique across the mesh).")
    overlaps: list[Overlap] = Field(default_factory=list, description="Overlapping cameras in the group.")

    @model_validator(mode="after")
    def _check(self) -> Group:
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError("a camera is listed twice")
        seen: set[str] = set()
        for overlap in self.overlaps:
            for cam in overlap.cameras:
                if cam not in self.cameras:
                    raise ValueError(f"overlap camera {cam!r} is not in the group's cameras")
                if cam in seen:
                    raise ValueError(f"camera {cam!r} is in more than one overlap (merge them into one)")
                seen.add(cam)
        return self

    @field_validator("cameras")
    @classmethod
    def _ids(cls, cameras: list[str]) -> list[str]:
        for cam in cameras:
            if not CAMERA_ID.match(cam):
                raise ValueError(f"camera id {cam!r} must be 1-64 letters, digits, '-' or '_'")
        return cameras


class AggregateConfig(Section):
    """The whole aggregator file."""

    zenoh: AggregateZenoh = Field(default_factory=AggregateZenoh, description="Zenoh session.")
    http: AggregateHttp = Field(default_factory=AggregateHttp, description="HTTP endpoint.")
    stale_after_s: float = Field(
        15.0, gt=0, le=86_400, description="A camera with no new count for this long is stale."
    )
    republish_s: float = Field(
        5.0, gt=0, le=3600, description="Totals are published on every change and at least this often."
    )
    groups: dict[str, Group] = Field(min_length=1, description="Named groups of cameras.")

    @field_validator("groups")
    @classmethod
    def _names(cls, groups: dict[str, Group]) -> dict[str, Group]:
        for name in groups:
            if not CAMERA_ID.match(name):
                raise ValueError(f"group name {name!r} must be 1-64 letters, digits, '-' or '_'")
        return groups


def load_aggregate_config(path: str | Path) -> AggregateConfig:
    """Read and validate ``path``; ``UsageError`` with ``file:line:col: key: problem`` on the first error."""
    return parse_yaml_model(
        read_config_text(path), str(path), AggregateConfig, shape="a mapping with at least 'groups'"
    )
