# rigconsole on the simulated rig (or real serial devices with --device and a config file).
# Binds 0.0.0.0 inside the container, so tokens are required; serves HTTPS (a self-signed
# certificate for RIGCONSOLE_TLS_SELF_SIGNED_HOST, made once in /data, fingerprint in the log):
#   docker build -t rigconsole .
#   docker run -p 8000:8000 -p 8080:8080 \
#     -e RIGCONSOLE_OPERATOR_TOKEN=... -e RIGCONSOLE_SUPERVISOR_TOKEN=... rigconsole
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY backend ./backend
COPY config ./config
COPY frontend ./frontend
RUN pip install --no-cache-dir -e .
ENV RIGCONSOLE_HOST=0.0.0.0 \
    RIGCONSOLE_REQUIRE_TOKENS=true \
    RIGCONSOLE_DB_PATH=/data/rigconsole.db \
    RIGCONSOLE_DATA_DIR=/data \
    RIGCONSOLE_TLS_SELF_SIGNED_HOST=localhost
VOLUME /data
EXPOSE 8000 8080
CMD ["rigconsole", "serve"]
