"""Remove credentials from source URLs before they reach a log line, a status or the API."""

from __future__ import annotations

import re
from urllib.parse import parse_qsl, urlencode, urlsplit, urlunsplit

_SECRET_QUERY_KEYS = frozenset(
    {"password", "passwd", "pass", "pwd", "token", "key", "apikey", "auth", "secret"}
)
_USERINFO = re.compile(r"(?P<scheme>[A-Za-z][A-Za-z0-9+.-]*://)[^/@\s]*@")


def redact_url(url: str) -> str:
    """``rtsp://admin:secret@10.0.0.5/s1?token=x`` -> ``rtsp://***@10.0.0.5/s1?token=***``.

    Plain paths come back unchanged. Anything that looks like ``user:pass@`` after a scheme is
    replaced even when the URL does not parse.
    """
    if "://" not in url:
        return url
    try:
        parts = urlsplit(url)
        netloc = parts.netloc
        if "@" in netloc:
            netloc = "***@" + netloc.rsplit("@", 1)[1]
        query = parts.query
        if query:
            pairs = [
                (k, "***" if k.lower() in _SECRET_QUERY_KEYS else v)
                for k, v in parse_qsl(query, keep_blank_values=True)
            ]
            query = urlencode(pairs, safe="*")
        return urlunsplit((parts.scheme, netloc, parts.path, query, parts.fragment))
    except ValueError:
        return _USERINFO.sub(lambda m: m.group("scheme") + "***@", url)


SHORT_SECRET = 4
"""Secrets shorter than this are replaced only where they stand alone (not inside a longer word):
a user called ``u`` must not turn "Connection refused" into "Connection ref***sed"."""


def redact_text(text: str, secrets: tuple[str, ...]) -> str:
    """Replace every URL with credentials and every literal secret in ``text`` (an error message);
    a secret shorter than ``SHORT_SECRET`` characters only where no letter or digit touches it."""
    text = _USERINFO.sub(lambda m: m.group("scheme") + "***@", text)
    for secret in secrets:
        if len(secret) >= SHORT_SECRET:
            text = text.replace(secret, "***")
        elif secret:
            text = re.sub(rf"(?<![A-Za-z0-9]){re.escape(secret)}(?![A-Za-z0-9])", "***", text)
    return text


def url_secrets(url: str) -> tuple[str, ...]:
    """The user name, password and secret query values of ``url`` (to scrub from error messages)."""
    if "://" not in url:
        return ()
    try:
        parts = urlsplit(url)
    except ValueError:
        return ()
    found = [s for s in (parts.password, parts.username) if s]
    found += [v for k, v in parse_qsl(parts.query) if k.lower() in _SECRET_QUERY_KEYS and v]
    # Percent-encoded forms appear in FFmpeg messages too.
    raw = parts.netloc.rsplit("@", 1)[0] if "@" in parts.netloc else ""
    found += [p for p in raw.split(":") if p]
    return tuple(sorted(set(found), key=len, reverse=True))
