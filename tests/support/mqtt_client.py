"""An independent MQTT client (Eclipse Paho) for nuni's MQTT tests: it
subscribes, prints every message it receives as one JSON line on stdout
({"topic", "payload", "retain", "t"}), and publishes what it is told on
stdin, one JSON line each ({"topic", "payload", "retain"}). Used as Home
Assistant and as a care home's dashboard would use a broker.

    mqtt_client.py PORT USER PASSWORD TOPIC...
"""
import json
import sys
import threading
import time

import paho.mqtt.client as mqtt


def main():
    port, user, password, topics = int(sys.argv[1]), sys.argv[2], sys.argv[3], sys.argv[4:]
    out_lock = threading.Lock()

    def say(obj):
        with out_lock:
            sys.stdout.write(json.dumps(obj) + "\n")
            sys.stdout.flush()

    client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id=f"test-{user}-{time.time_ns()}")
    client.username_pw_set(user, password)

    def on_connect(c, userdata, flags, reason_code, properties):
        say({"connected": str(reason_code)})
        for t in topics:
            c.subscribe(t, qos=1)

    def on_message(c, userdata, msg):
        try:
            payload = msg.payload.decode("utf-8")
        except UnicodeDecodeError:
            payload = msg.payload.hex()
        say({"topic": msg.topic, "payload": payload, "retain": bool(msg.retain), "t": time.time()})

    def on_subscribe(c, userdata, mid, reason_codes, properties):
        say({"subscribed": [str(r) for r in reason_codes]})

    client.on_connect = on_connect
    client.on_message = on_message
    client.on_subscribe = on_subscribe
    client.connect("127.0.0.1", port, keepalive=30)
    client.loop_start()
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        cmd = json.loads(line)
        info = client.publish(cmd["topic"], cmd["payload"], qos=1, retain=cmd.get("retain", False))
        info.wait_for_publish(5)
        say({"published": cmd["topic"]})
    client.loop_stop()
    client.disconnect()


if __name__ == "__main__":
    main()
