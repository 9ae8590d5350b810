# The edge half of a cloud deployment: only what must stay beside the glove and the arm.
# Both connect to the cloud broker over TLS:
#   GREENTWIN_CLOUD_BROKER=broker.example.org docker compose -f docker-compose.edge.yml up -d
# The glove and the arm board are passed in as devices (GREENTWIN_GLOVE_DEVICE,
# GREENTWIN_ARM_DEVICE); set GREENTWIN_GLOVE_SOURCE=serial and GREENTWIN_ARM_DRIVER=serial.

x-cloud-bus: &cloud-bus
  GREENTWIN_MQTT_HOST: ${GREENTWIN_CLOUD_BROKER:?Variable not set}
  GREENTWIN_MQTT_PORT: "8883"
  GREENTWIN_MQTT_TLS: "true"
  GREENTWIN_MQTT_CA_FILE: /certs/ca.crt
  GREENTWIN_MQTT_SITE: ${GREENTWIN_SITE:-gh1}

services:
  glove_ingest:
    extends: { file: compose/services.yml, service: glove_ingest }
    environment:
      <<: *cloud-bus
    volumes:
      - ${GREENTWIN_CERTS_DIR:-./certs}:/certs:ro
    devices:
      - ${GREENTWIN_GLOVE_DEVICE:-/dev/null}:/dev/glove

  arm_commander:
    extends: { file: compose/services.yml, service: arm_commander }
    environment:
      <<: *cloud-bus
    volumes:
      - ${GREENTWIN_CERTS_DIR:-./certs}:/certs:ro
    devices:
      - ${GREENTWIN_ARM_DEVICE:-/dev/null}:/dev/arm

volumes:
  arm-data:
