"""The add-on's pure-Python parts (client.py, bvh.py) without Blender.

python3 tests/blender/client_test.py [CMU.bvh]
"""

import http.server
import importlib.util
import json
import os
import socket
import sys
import threading
import time
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
PKG = os.path.join(HERE, "..", "..", "clients", "blender", "mocapdb_blender")
BVH_FILE = sys.argv.pop(1) if len(sys.argv) > 1 else None


def load(name):
    # By path: the package's __init__ imports bpy.
    spec = importlib.util.spec_from_file_location(
        "mocapdb_" + name, os.path.join(PKG, name + ".py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


client = load("client")
bvh = load("bvh")


class Handler(http.server.BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def log_message(self, *args):
        pass

    def answer(self, status, body, ctype="application/json"):
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Connection", "close")
        self.end_headers()
        self.wfile.write(data)

    def do_POST(self):
        if self.path.startswith("/early401"):
            # Answer before reading the body, then close: what the server
            # does for a bad token on a large upload.
            self.answer(401, {"error": {"code": "unauthorized",
                                        "message": "the token is wrong"}})
            self.close_connection = True
            try:
                self.connection.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            return
        n = int(self.headers.get("Content-Length", 0))
        body = self.rfile.read(n)
        if self.path.startswith("/echo"):
            self.answer(200, {"bytes": len(body),
                              "auth": self.headers.get("Authorization"),
                              "type": self.headers.get("Content-Type")})
        else:
            self.do_GET()

    def do_GET(self):
        if self.path.startswith("/bad"):
            self.answer(400, {"error": {"code": "invalid_argument",
                                        "message": "k must be from 1"}})
        elif self.path.startswith("/text500"):
            self.answer(500, b"it broke", "text/plain")
        elif self.path.startswith("/slow"):
            time.sleep(1.5)
            self.answer(200, {})
        else:
            self.answer(200, {"ok": True})


class ClientTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        cls.httpd.daemon_threads = True
        cls.url = "http://127.0.0.1:%d" % cls.httpd.server_address[1]
        threading.Thread(target=cls.httpd.serve_forever, daemon=True).start()

    @classmethod
    def tearDownClass(cls):
        cls.httpd.shutdown()

    def test_ok_sends_token_and_type(self):
        j = client.request_json("POST", self.url + "/echo", body=b"x" * 1000,
                                content_type="application/x-bvh", token="T")
        self.assertEqual(j, {"bytes": 1000, "auth": "Bearer T",
                             "type": "application/x-bvh"})

    def test_server_message_of_a_4xx(self):
        with self.assertRaises(client.ApiError) as e:
            client.request("GET", self.url + "/bad")
        self.assertEqual(e.exception.status, 400)
        self.assertEqual(e.exception.code, "invalid_argument")
        self.assertEqual(str(e.exception),
                         "server error 400 invalid_argument: k must be from 1")

    def test_non_json_error_body(self):
        with self.assertRaises(client.ApiError) as e:
            client.request("GET", self.url + "/text500")
        self.assertEqual(str(e.exception), "server error 500: it broke")

    def test_early_401_on_a_large_body(self):
        # 8 MB cannot fit the socket buffers: the send fails mid-way and
        # the answer must still be read.
        for _ in range(3):
            with self.assertRaises(client.ApiError) as e:
                client.request("POST", self.url + "/early401",
                               body=b"x" * (8 << 20), token="nope")
            self.assertEqual(e.exception.status, 401, str(e.exception))
            self.assertIn("wants a token (401: the token is wrong)",
                          str(e.exception))

    def test_timeout(self):
        t0 = time.monotonic()
        with self.assertRaises(client.ApiError) as e:
            client.request("GET", self.url + "/slow", timeout=0.3)
        self.assertLess(time.monotonic() - t0, 1.2)
        self.assertIn("did not answer within 0.3 s", str(e.exception))

    def test_connection_refused(self):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()  # nothing listens there now
        with self.assertRaises(client.ApiError) as e:
            client.request("GET", "http://127.0.0.1:%d/v1/ready" % port)
        self.assertIn("no mocapdb server at 127.0.0.1:%d (connection "
                      "refused)" % port, str(e.exception))
        self.assertIsNone(e.exception.status)

    def test_build_url(self):
        self.assertEqual(
            client.build_url(" localhost:8080/ ", "/v1/query",
                             {"k": 5, "label": "a b"}),
            "http://localhost:8080/v1/query?k=5&label=a+b")

    def test_job_result_error_and_cancel(self):
        j = client.Job(lambda: 42, "sum")
        self.assertTrue(j.wait(5))
        self.assertEqual((j.result, j.error), (42, None))

        def boom():
            raise KeyError("x")
        j = client.Job(boom, "boom")
        j.wait(5)
        self.assertEqual(str(j.error), "boom failed: KeyError: 'x'")
        gate = threading.Event()
        j = client.Job(lambda: gate.wait(5), "slow")
        self.assertFalse(j.done())
        j.cancel()
        self.assertTrue(j.cancelled)
        gate.set()
        self.assertTrue(j.wait(5))


class BvhTest(unittest.TestCase):
    TEXT = """HIERARCHY
ROOT Hips
{
  OFFSET 0 1 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 2 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 1.5 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.0333333
0 1 0 0 0 0 10 20 30
1 1 0 0 0 0 11 21 31
"""

    def test_parse_write_round_trip(self):
        b = bvh.parse(self.TEXT)
        self.assertEqual([j.name for j in b.joints], ["Hips", "Spine"])
        self.assertEqual(b.joints[1].parent, 0)
        self.assertEqual(b.joints[1].end_site, (0.0, 1.5, 0.0))
        self.assertAlmostEqual(b.fps, 30.0, places=3)
        self.assertEqual(b.frames[1][-3:], [11.0, 21.0, 31.0])
        again = bvh.parse(bvh.write(b))
        self.assertEqual(again.frames, b.frames)
        self.assertEqual([j.channels for j in again.joints],
                         [j.channels for j in b.joints])

    def test_errors_name_the_line(self):
        bad = self.TEXT.replace("OFFSET 0 2 0", "OFFSET 0 two 0")
        with self.assertRaisesRegex(bvh.BvhError,
                                    r"^answer:8: expected y, got 'two'$"):
            bvh.parse(bad, "answer")
        short = self.TEXT.replace("1 1 0 0 0 0 11 21 31\n", "")
        with self.assertRaisesRegex(bvh.BvhError, "2 frames announced"):
            bvh.parse(short)
        huge = self.TEXT.replace("Frames: 2", "Frames: 999999999")
        with self.assertRaisesRegex(bvh.BvhError, "out of bounds"):
            bvh.parse(huge)

    @unittest.skipUnless(BVH_FILE, "no CMU BVH given")
    def test_cmu_file(self):
        with open(BVH_FILE) as f:
            b = bvh.parse(f.read(), BVH_FILE)
        self.assertEqual(len(b.joints), 31)
        self.assertEqual(len(bvh.parse(bvh.write(b)).frames), len(b.frames))


if __name__ == "__main__":
    unittest.main(verbosity=2)
