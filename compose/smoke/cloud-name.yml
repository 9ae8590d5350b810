# Test-only (scripts/compose-smoke.sh): the network between the "VM" and the "edge" on one
# engine. The cloud broker joins it under the name in its certificate, as a VM's DNS name.
services:
  broker:
    networks:
      default:
      uplink:
        aliases: [cloud-broker]

networks:
  uplink:
    external: true
    name: ${GREENTWIN_SMOKE_UPLINK:?Variable not set}
