# Test-only (scripts/compose-smoke.sh): the edge half dials the cloud broker across the
# uplink network, as it would across the internet.
networks:
  default:
    external: true
    name: ${GREENTWIN_SMOKE_UPLINK:?Variable not set}
