"""Fetches a /metrics page and parses it with the Prometheus project's own
OpenMetrics parser (strict: a malformed exposition raises). Prints JSON:
the content type, every sample as NAME{LABELS} -> value, and each family's
type and unit."""
import json
import sys
import urllib.request

from prometheus_client.openmetrics.parser import text_string_to_metric_families

with urllib.request.urlopen(sys.argv[1], timeout=10) as r:
    content_type = r.headers["Content-Type"]
    text = r.read().decode()
families = list(text_string_to_metric_families(text))
samples = {}
for f in families:
    for s in f.samples:
        labels = ",".join(f'{k}="{v}"' for k, v in sorted(s.labels.items()))
        samples[f"{s.name}{{{labels}}}"] = s.value
print(json.dumps({
    "content_type": content_type,
    "samples": samples,
    "types": {f.name: f.type for f in families},
    "units": {f.name: f.unit for f in families},
}))
