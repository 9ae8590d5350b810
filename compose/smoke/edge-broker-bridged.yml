# Test-only (scripts/compose-smoke.sh): the edge broker with mosquitto/bridge.conf.in filled
# in (TLS to cloud-broker:8883) and the CA, on the uplink network beside its own.
services:
  broker:
    volumes:
      - ${GREENTWIN_SMOKE_BRIDGE_CONF:?Variable not set}:/mosquitto/config/conf.d/bridge.conf:ro
      - ${GREENTWIN_CERTS_DIR:?Variable not set}:/mosquitto/certs:ro
    networks: [default, uplink]

networks:
  uplink:
    external: true
    name: ${GREENTWIN_SMOKE_UPLINK:?Variable not set}
