"""docker-compose.yml and server/Dockerfile match the service's defaults (no compose client or
engine runs here, so the file is parsed and checked)."""

from pathlib import Path

import yaml

from server.settings import ServiceSettings

REPO = Path(__file__).resolve().parents[2]


def test_compose_matches_the_service():
    doc = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    ((name, svc),) = doc["services"].items()
    defaults = ServiceSettings(_env_file=None)
    assert svc["command"] == ["make", "serve"]  # the README's first command
    dockerfile = REPO / svc["build"]["context"] / svc["build"]["dockerfile"]
    text = dockerfile.read_text()
    assert 'CMD ["make", "serve"]' in text and "WORKDIR /app" in text
    env = svc["environment"]
    assert (
        int(env["PILCO_PORT"]) == defaults.port
        and int(env["PILCO_VISER_PORT"]) == defaults.viser_port
    )
    published = {p.rsplit(":", 2)[-1]: p for p in svc["ports"]}
    assert set(published) == {str(defaults.port), str(defaults.viser_port)}
    for inside, spec in published.items():
        assert spec.split(":")[-2] == inside  # host port = container port
    assert f"EXPOSE {defaults.port} {defaults.viser_port}" in text
    (volume,) = svc["volumes"]
    source, target = volume.split(":")
    assert target == f"/app/{defaults.data}" and source in doc["volumes"]
    # off loopback the API needs a token, which the environment passes through
    assert env["PILCO_HOST"] == "0.0.0.0" and "PILCO_TOKEN" in env
    assert ServiceSettings(host=env["PILCO_HOST"]).needs_token
