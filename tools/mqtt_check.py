#!/usr/bin/env python3
"""Peer check of `run --mqtt` with paho-mqtt (PyPI) and jsonschema against a real Mosquitto
started here (a free loopback port, its own directory):

1. paho subscribes to a bench's `board` and `samples` and decodes every sample record with the
   schema the bridge publishes (retained) under gyrobridge/v1/schema/samples; the board is the
   one the bridge uses; sequence numbers run without a gap across the batches.
2. The bridge killed with SIGKILL: its retained status turns `offline` (the last will) within
   1.5 keep-alives (5 s) and a little.
3. `--mqtt-commands`: `cmd/rate` with an MQTT 5 response topic and correlation data is
   answered there with the board's ack (and the new board follows); `cmd/stop` without one is
   answered on `cmd/stop/ack` and ends the run with exit 0.
4. TLS (mqtts://): with --mqtt-ca the CA that signed the broker's certificate, samples reach a
   paho client on the same TLS listener; with another CA, one clear line and exit 1.
5. A broker that wants a password: a wrong one is refused with one clear line on stderr and
   exit 1.

Usage: tools/.venv/bin/python tools/mqtt_check.py target/release/gyrobridge
"""
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time

import jsonschema
import paho.mqtt.client as mqtt

BIN = sys.argv[1]
KEEP_ALIVE_S = 5


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def broker(d, extra=""):
    port = free_port()
    conf = os.path.join(d, f"m{port}.conf")
    with open(conf, "w") as f:
        # Started as root, mosquitto would switch to its own user, which cannot read our
        # files (as any other user, `user` is ignored).
        f.write(f"listener {port} 127.0.0.1\nuser root\n{extra}")
    if "password_file" not in extra:
        with open(conf, "a") as f:
            f.write("allow_anonymous true\n")
    p = subprocess.Popen(["mosquitto", "-c", conf], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(200):
        try:
            socket.create_connection(("127.0.0.1", port), 0.1).close()
            return p, port
        except OSError:
            time.sleep(0.02)
    sys.exit("mosquitto did not start")


def wait_for(path):
    for _ in range(300):
        if os.path.exists(path):
            return
        time.sleep(0.02)
    sys.exit(f"{path} never appeared")


def sim(d, name):
    link = os.path.join(d, name)
    p = subprocess.Popen([BIN, "sim", "uart", "--rate", "1000", "--seed", "8", "--once", "--link", link],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wait_for(link)
    return p, link


class Sub:
    def __init__(self, port, topics):
        self.got = {}
        self.c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, protocol=mqtt.MQTTv5)
        self.c.on_message = lambda c, u, m: self.got.setdefault(m.topic, []).append(m.payload)
        self.c.connect("127.0.0.1", port)
        for t in topics:
            self.c.subscribe(t, qos=1)
        self.c.loop_start()

    def wait(self, cond, timeout):
        t0 = time.time()
        while not cond():
            if time.time() - t0 > timeout:
                return False
            time.sleep(0.05)
        return True

    def stop(self):
        self.c.loop_stop()
        self.c.disconnect()


def decode(d):
    mq, port = broker(d)
    s_proc, link = sim(d, "a")
    sub = Sub(port, ["gyrobridge/v1/rack-1/board", "gyrobridge/v1/rack-1/samples", "gyrobridge/v1/schema/samples"])
    run = subprocess.Popen([BIN, "run", "--uart", link, "--seconds", "3", "--quiet", "--output", "/dev/null",
                            "--mqtt", f"mqtt://127.0.0.1:{port}", "--bench", "rack-1"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert run.wait(timeout=30) == 0, run.stderr.read().decode()
    s_proc.wait(timeout=10)
    sub.wait(lambda: len(sub.got.get("gyrobridge/v1/rack-1/samples", [])) >= 55, 5)
    sub.stop()
    mq.kill()
    schema = json.loads(sub.got["gyrobridge/v1/schema/samples"][-1])
    board = json.loads(sub.got["gyrobridge/v1/rack-1/board"][-1])
    assert board["serial"] == "SIM-0001" and board["sample_rate_hz"] == 1000, board
    names = [c["name"] for c in board["channels"]]
    seqs = []
    for payload in sub.got["gyrobridge/v1/rack-1/samples"]:
        batch = json.loads(payload)
        assert batch["bench"] == "rack-1" and isinstance(batch["run"], int), batch.keys()
        for r in batch["records"]:
            jsonschema.validate(r, schema)
            assert list(r["rate_dps"].keys()) == names, r["rate_dps"]
            seqs.append(r["seq"])
    batches = [json.loads(p)["batch"] for p in sub.got["gyrobridge/v1/rack-1/samples"]]
    assert batches == list(range(len(batches))), batches[:10]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "every sample, in order"
    assert len(seqs) >= 2900, len(seqs)
    print(f"paho: {len(seqs)} samples in {len(batches)} batches decoded with the published schema, "
          f"in order without a gap; board {board['serial']} with gyros {names}")


def last_will(d):
    mq, port = broker(d)
    s_proc, link = sim(d, "b")
    sub = Sub(port, ["gyrobridge/v1/rack-2/status"])
    run = subprocess.Popen([BIN, "run", "--uart", link, "--seconds", "60", "--quiet", "--output", "/dev/null",
                            "--mqtt", f"mqtt://127.0.0.1:{port}", "--bench", "rack-2"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    status = lambda: sub.got.get("gyrobridge/v1/rack-2/status", [b""])[-1]  # noqa: E731
    assert sub.wait(lambda: status() == b"online", 10), sub.got
    run.send_signal(signal.SIGKILL)
    run.wait()
    t0 = time.time()
    ok = sub.wait(lambda: status() == b"offline", 1.5 * KEEP_ALIVE_S + 2)
    took = time.time() - t0
    sub.stop()
    s_proc.kill()
    mq.kill()
    assert ok, f"no offline within {1.5 * KEEP_ALIVE_S + 2} s: {sub.got}"
    print(f"paho: bridge killed with SIGKILL: status offline (the last will) after {took:.1f} s "
          f"(keep-alive {KEEP_ALIVE_S} s)")


def wrong_password(d):
    pw = os.path.join(d, "passwd")
    open(pw, "w").close()
    subprocess.run(["mosquitto_passwd", "-b", pw, "bench", "right"], check=True)
    os.chmod(pw, 0o600)
    mq, port = broker(d, f"allow_anonymous false\npassword_file {pw}\n")
    s_proc, link = sim(d, "c")
    env = dict(os.environ, GYROBRIDGE_MQTT_PASSWORD="wrong")
    out = subprocess.run([BIN, "run", "--uart", link, "--seconds", "20", "--quiet", "--output", "/dev/null",
                          "--mqtt", f"mqtt://127.0.0.1:{port}", "--bench", "rack-3", "--mqtt-user", "bench"],
                         capture_output=True, env=env, timeout=30)
    s_proc.kill()
    mq.kill()
    err = out.stderr.decode().strip().splitlines()
    assert out.returncode == 1, (out.returncode, err)
    refusal = [line for line in err if "refused the connection" in line]
    assert len(refusal) == 1 and "password" in refusal[0], err
    assert not any("not delivered" in line for line in err), err
    print(f"wrong password: exit 1, {refusal[0]!r}")


def commands(d):
    from paho.mqtt.packettypes import PacketTypes
    from paho.mqtt.properties import Properties
    mq, port = broker(d)
    s_proc, link = sim(d, "e")
    base = "gyrobridge/v1/rack-4"
    sub = Sub(port, [f"{base}/status", f"{base}/board", "lab/replies", f"{base}/cmd/stop/ack"])
    props = {}
    sub.c.on_message = lambda c, u, m: (sub.got.setdefault(m.topic, []).append(m.payload),
                                        props.setdefault(m.topic, []).append(m.properties))
    run = subprocess.Popen([BIN, "run", "--uart", link, "--seconds", "60", "--quiet", "--output", "/dev/null",
                            "--mqtt", f"mqtt://127.0.0.1:{port}", "--bench", "rack-4", "--mqtt-commands"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    assert sub.wait(lambda: sub.got.get(f"{base}/status", [b""])[-1] == b"online", 10), sub.got
    time.sleep(1.0)
    p = Properties(PacketTypes.PUBLISH)
    p.ResponseTopic = "lab/replies"
    p.CorrelationData = b"req-17"
    sub.c.publish(f"{base}/cmd/rate", json.dumps({"hz": 500}), qos=1, properties=p)
    assert sub.wait(lambda: sub.got.get("lab/replies"), 10), sub.got.keys()
    reply = json.loads(sub.got["lab/replies"][0])
    assert reply["ok"] and reply["ack"] == "ok", reply
    assert props["lab/replies"][0].CorrelationData == b"req-17", props["lab/replies"][0]
    assert sub.wait(lambda: any(json.loads(b)["sample_rate_hz"] == 500 for b in sub.got.get(f"{base}/board", [])), 5)
    sub.c.publish(f"{base}/cmd/stop", b"", qos=1)
    assert sub.wait(lambda: sub.got.get(f"{base}/cmd/stop/ack"), 10), sub.got.keys()
    stop = json.loads(sub.got[f"{base}/cmd/stop/ack"][0])
    assert stop["ok"] and stop["ack"] == "ok", stop
    code = run.wait(timeout=20)
    sub.stop()
    s_proc.kill()
    mq.kill()
    assert code == 0, run.stderr.read().decode()
    print(f"commands: rate answered on the response topic with its correlation data {reply}; "
          f"stop answered on cmd/stop/ack {stop}, the run exited 0")


def make_ca(d, name):
    key, crt = os.path.join(d, f"{name}.key"), os.path.join(d, f"{name}.pem")
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj",
                    f"/CN={name}", "-keyout", key, "-out", crt], check=True, capture_output=True)
    return key, crt


def tls(d):
    ca_key, ca = make_ca(d, "lab-ca")
    _, other_ca = make_ca(d, "other-ca")
    key, csr, crt = (os.path.join(d, f"broker.{e}") for e in ("key", "csr", "pem"))
    ext = os.path.join(d, "san.ext")
    with open(ext, "w") as f:
        f.write("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    subprocess.run(["openssl", "req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=localhost",
                    "-keyout", key, "-out", csr], check=True, capture_output=True)
    subprocess.run(["openssl", "x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial",
                    "-days", "2", "-extfile", ext, "-out", crt], check=True, capture_output=True)
    mq, port = broker(d, f"cafile {ca}\ncertfile {crt}\nkeyfile {key}\n")
    got = []
    c = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, protocol=mqtt.MQTTv5)
    c.tls_set(ca_certs=ca)
    c.on_message = lambda cl, u, m: got.append(m.topic)
    c.connect("localhost", port)
    c.subscribe("gyrobridge/v1/rack-5/#", qos=1)
    c.loop_start()
    s_proc, link = sim(d, "t")
    run = subprocess.run([BIN, "run", "--uart", link, "--seconds", "2", "--quiet", "--output", "/dev/null",
                          "--mqtt", f"mqtts://localhost:{port}", "--mqtt-ca", ca, "--bench", "rack-5"],
                         capture_output=True, timeout=30)
    s_proc.wait(timeout=10)
    time.sleep(0.5)
    c.loop_stop()
    assert run.returncode == 0, run.stderr.decode()
    n = got.count("gyrobridge/v1/rack-5/samples")
    assert n >= 30 and "gyrobridge/v1/rack-5/board" in got, (n, set(got))
    s_proc, link = sim(d, "u")
    bad = subprocess.run([BIN, "run", "--uart", link, "--seconds", "20", "--quiet", "--output", "/dev/null",
                          "--mqtt", f"mqtts://localhost:{port}", "--mqtt-ca", other_ca, "--bench", "rack-6"],
                         capture_output=True, timeout=30)
    s_proc.kill()
    mq.kill()
    err = bad.stderr.decode().strip().splitlines()
    refusal = [line for line in err if "not trusted" in line]
    assert bad.returncode == 1 and len(refusal) == 1, (bad.returncode, err)
    print(f"mqtts: {n} sample batches over TLS to paho; another CA: exit 1, {refusal[0]!r}")


with tempfile.TemporaryDirectory() as d:
    decode(d)
    tls(d)
    last_will(d)
    commands(d)
    wrong_password(d)
