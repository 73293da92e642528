# fisheye occupancy - the edge daemon, CPU only.
#   docker build -f deploy/Dockerfile -t fisheye-occupancy:0.1.0 .        (from the repository root)
#   docker run -p 8080:8080 -v $PWD/config.yaml:/etc/occupancy/config.yaml:ro \
#              -v occupancy-data:/var/lib/occupancy fisheye-occupancy:0.1.0
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# opencv-python-headless still links GLib's threads library (PyAV's wheels bundle FFmpeg and
# libx264). The RTSP server (rtsp.enabled) is GStreamer's gst-rtsp-server run by Debian's
# /usr/bin/python3 with python3-gi (rtsp.python), beside this image's Python.
RUN apt-get update \
    && apt-get install -y --no-install-recommends libglib2.0-0 \
       python3-gi gir1.2-gst-rtsp-server-1.0 gstreamer1.0-plugins-base gstreamer1.0-plugins-good \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/occupancy
# The tested releases (requirements/lock.txt, pip constraints): its torch== line is the one place for
# torch's version. The CPU build of PyTorch first (its own index), so that installing the project
# finds it satisfied.
COPY requirements/lock.txt ./requirements/lock.txt
RUN pip install "$(grep -m1 '^torch==' requirements/lock.txt)" --index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml README.md ./
COPY models ./models
COPY service ./service
COPY clients ./clients
# The bundled weights (models/weights) and the web client (clients/web) are package data.
RUN pip install -c requirements/lock.txt . && rm -rf build ./*.egg-info

RUN groupadd --system --gid 10001 occupancy \
    && useradd --system --uid 10001 --gid occupancy --home-dir /var/lib/occupancy --shell /usr/sbin/nologin occupancy \
    && mkdir -p /var/lib/occupancy /etc/occupancy \
    && chown occupancy:occupancy /var/lib/occupancy
VOLUME ["/var/lib/occupancy"]
USER 10001:10001

# 8080: HTTP API and web pages; 7447: Zenoh, when the daemon listens (peer or router mode);
# 8554: RTSP, when rtsp.enabled (set rtsp.host: 0.0.0.0 in the config, or --rtsp 0.0.0.0:8554).
EXPOSE 8080 7447 8554

# No curl in the slim image: the health check is Python's urllib against the open health route.
HEALTHCHECK --interval=30s --timeout=5s --start-period=120s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8080/api/v1/health', timeout=4).status == 200 else 1)"]

ENTRYPOINT ["occupancy"]
CMD ["serve", "--config", "/etc/occupancy/config.yaml", "--http", "0.0.0.0:8080", "--data-dir", "/var/lib/occupancy"]
