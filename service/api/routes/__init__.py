"""One router per resource: health, cameras, history, media (JPEG/MJPEG), streams (WebSockets),
metrics, and the web pages."""
