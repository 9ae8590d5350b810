# greentwin in the cloud: the VM runs the broker (TLS on 8883), Node-RED, the predictor, the
# twin and the latency probe. The edge host runs docker-compose.edge.yml (glove ingest and the
# arm commander), which connects to this broker over TLS.
#   docker compose -f docker-compose.cloud.yml up -d
# Put the broker's certificate, key and CA under ./certs (server.crt, server.key, ca.crt).

x-after-broker: &after-broker
  depends_on:
    broker:
      condition: service_healthy

services:
  broker:
    extends: { file: compose/services.yml, service: broker }
    ports:
      - "${GREENTWIN_MQTT_TLS_PUBLISH_PORT:-8883}:8883"
    volumes:
      - ./mosquitto/tls.conf:/mosquitto/config/conf.d/tls.conf:ro
      - ${GREENTWIN_CERTS_DIR:-./certs}:/mosquitto/certs:ro
  nodered:
    extends: { file: compose/services.yml, service: nodered }
    <<: *after-broker
  predictor:
    extends: { file: compose/services.yml, service: predictor }
    <<: *after-broker
  twin_state:
    extends: { file: compose/services.yml, service: twin_state }
    <<: *after-broker
  latency_probe:
    extends: { file: compose/services.yml, service: latency_probe }
    <<: *after-broker

volumes:
  broker-data:
  nodered-data:
  twin-data:
