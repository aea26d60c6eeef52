"""HTTP to `mocapdb serve` with the standard library only (no bpy here).

Everything in this module may run in a worker thread: it must never touch
bpy. Errors come out as ApiError with a message a user can act on.
"""

import http.client
import json
import socket
import threading
import time
import urllib.parse

# Bodies larger than this are refused rather than read (a retargeted BVH of
# a long range at 120 fps is a few MB).
MAX_RESPONSE_BYTES = 256 * 1024 * 1024


class ApiError(Exception):
    """A failed request: message for the user, HTTP status (or None when
    the server was not reached) and the server's error code."""

    def __init__(self, message, status=None, code=None):
        super().__init__(message)
        self.status = status
        self.code = code


def _server_message(body):
    """The message of the API's one error shape {"error": {code, message}}."""
    try:
        j = json.loads(body.decode("utf-8", "replace"))
        e = j.get("error", {})
        return e.get("code"), e.get("message")
    except (ValueError, AttributeError):
        text = body.decode("utf-8", "replace").strip()
        return None, text[:300] or None


def build_url(base, path, params=None):
    base = base.strip().rstrip("/")
    if not base.startswith(("http://", "https://")):
        base = "http://" + base
    url = base + path
    if params:
        url += "?" + urllib.parse.urlencode(params)
    return url


def _timeout_error(server, timeout):
    return ApiError("the server at %s did not answer within %g s (timeout "
                    "in the add-on's preferences)" % (server, timeout))


def _send(conn, method, target, body, headers):
    """Sends the request; the server may answer (401, 413) and close before
    the body is all sent: then its answer is read all the same."""
    try:
        conn.request(method, target, body=body, headers=headers)
    except (BrokenPipeError, ConnectionResetError):
        pass
    return conn.getresponse()


def request(method, url, body=None, content_type=None, token="", timeout=30.0):
    """One request; returns the response body (bytes) of a 2xx answer.

    http.client, not urllib: urllib drops the server's early answer (a 401
    before a large body is read) for a broken pipe. No proxies.
    """
    parts = urllib.parse.urlsplit(url)
    server = parts.netloc
    headers = {"User-Agent": "mocapdb-blender", "Accept": "*/*"}
    if token:
        headers["Authorization"] = "Bearer " + token
    if content_type:
        headers["Content-Type"] = content_type
    target = parts.path or "/"
    if parts.query:
        target += "?" + parts.query
    cls = (http.client.HTTPSConnection if parts.scheme == "https"
           else http.client.HTTPConnection)
    try:
        conn = cls(parts.hostname, parts.port, timeout=timeout)
    except (ValueError, http.client.InvalidURL) as e:
        raise ApiError("bad server URL %r: %s" % (url, e)) from None
    try:
        r = _send(conn, method, target, body, headers)
        data = r.read(MAX_RESPONSE_BYTES + 1)
    except ConnectionRefusedError:
        raise ApiError(
            "no mocapdb server at %s (connection refused): start one with "
            "'mocapdb serve', or fix the URL in Preferences > Add-ons > "
            "mocapdb" % server) from None
    except (socket.timeout, TimeoutError):
        raise _timeout_error(server, timeout) from None
    except socket.gaierror as e:
        raise ApiError("cannot find the server %s: %s"
                       % (parts.hostname, e)) from None
    except (http.client.HTTPException, OSError) as e:
        raise ApiError("connection to %s failed: %s: %s"
                       % (server, type(e).__name__, e)) from None
    finally:
        conn.close()
    if len(data) > MAX_RESPONSE_BYTES:
        raise ApiError("the answer is larger than %d MB"
                       % (MAX_RESPONSE_BYTES >> 20))
    if 200 <= r.status < 300:
        return data
    code, message = _server_message(data)
    if r.status == 401:
        detail = ": " + message if message else ""
        raise ApiError(
            "the server at %s wants a token (401%s): set it in Preferences "
            "> Add-ons > mocapdb" % (server, detail), 401, code)
    raise ApiError("server error %d%s: %s" % (
        r.status, " " + code if code else "", message or r.reason),
        r.status, code)


def request_json(*args, **kwargs):
    data = request(*args, **kwargs)
    try:
        return json.loads(data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as e:
        raise ApiError("the server's answer is not JSON: %s" % e) from None


class Job:
    """Runs fn() in a daemon thread. The main thread polls done(); a
    cancelled job's result is dropped when it arrives (urllib cannot be
    interrupted mid-read; the timeout bounds how long the thread lives)."""

    def __init__(self, fn, label=""):
        self.label = label
        self.started = time.monotonic()
        self.cancelled = False
        self.result = None
        self.error = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(fn,),
                                        name="mocapdb-" + label, daemon=True)
        self._thread.start()

    def _run(self, fn):
        try:
            self.result = fn()
        except ApiError as e:
            self.error = e
        except Exception as e:  # a bug, not a server answer: say what it was
            self.error = ApiError("%s failed: %s: %s"
                                  % (self.label, type(e).__name__, e))
        finally:
            self._done.set()

    def done(self):
        return self._done.is_set()

    def wait(self, timeout=None):
        return self._done.wait(timeout)

    def cancel(self):
        self.cancelled = True

    def elapsed(self):
        return time.monotonic() - self.started
