# The greentwin broker: Eclipse Mosquitto with the project's config and ACLs; the password
# file is built at start from GREENTWIN_MQTT_PASSWORD_<USER> by make-passwd.sh.
# MOSQUITTO_BASE: the official (Alpine) image, or the Debian stand-in of scripts/docker-bases.sh.
ARG MOSQUITTO_BASE=eclipse-mosquitto:2.0.18
FROM ${MOSQUITTO_BASE}
# bash for the entrypoint and the healthcheck; the Debian stand-in has it already.
RUN command -v bash >/dev/null || apk add --no-cache bash
COPY mosquitto.conf /mosquitto/config/mosquitto.conf
# In a container Mosquitto's stdout is a pipe, block-buffered: `docker logs` showed no
# connection line for minutes. stderr is unbuffered.
RUN sed -i 's/^log_dest stdout$/log_dest stderr/' /mosquitto/config/mosquitto.conf \
 && grep -q '^log_dest stderr$' /mosquitto/config/mosquitto.conf
COPY acl /mosquitto/config/acl
RUN mkdir -p /mosquitto/config/conf.d
COPY make-passwd.sh /mosquitto/config/make-passwd.sh
COPY docker-entrypoint.sh /greentwin-entrypoint.sh
ENTRYPOINT ["bash", "/greentwin-entrypoint.sh"]
CMD ["mosquitto", "-c", "/mosquitto/config/mosquitto.conf"]
