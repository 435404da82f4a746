"""The gemini editor against a local fake of the generateContent endpoint."""

from __future__ import annotations

import base64
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from imengine_core.edit.config import GeminiConfig
from imengine_core.edit.gemini import DEFAULT_GEMINI_MODEL, GeminiEditor, decode_image, encode_png
from imengine_core.edit.protocol import EditError, fit_to_resolution
from imengine_core.geometry.camera import Camera, intrinsics_from_fovy

W, H = 64, 48
MODEL = "fake-image-model"
PROMPT = "Please generate an image to hang the mug on the mug tree."


class _Rendered:
    def __init__(self):
        rng = np.random.default_rng(0)
        self.rgb = rng.integers(0, 255, size=(H, W, 3), dtype=np.uint8)
        self.camera = Camera(intrinsics_from_fovy(50, W, H), np.eye(4), W, H)


def _png_b64(img: np.ndarray) -> str:
    return base64.b64encode(encode_png(img)).decode()


def _b64decode(s: str) -> bytes:
    """Standard or URL-safe base64, padded or not (the client sends URL-safe)."""
    return base64.urlsafe_b64decode(s.replace("+", "-").replace("/", "_") + "=" * (-len(s) % 4))


class FakeGemini:
    """Serves scripted answers and keeps every request it got."""

    def __init__(self):
        self.answers: list[tuple[int, dict]] = []
        self.requests: list[dict] = []
        fake = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_POST(self):
                body = self.rfile.read(int(self.headers.get("Content-Length", 0)))
                fake.requests.append({"path": self.path, "headers": dict(self.headers), "json": json.loads(body)})
                code, payload = fake.answers.pop(0) if fake.answers else (500, {"error": {"code": 500}})
                data = json.dumps(payload).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture()
def fake():
    f = FakeGemini()
    yield f
    f.close()


def _image_answer(img: np.ndarray) -> tuple[int, dict]:
    return 200, {"candidates": [{"content": {"role": "model", "parts": [
        {"text": "Here is the edited image."},
        {"inlineData": {"mimeType": "image/png", "data": _png_b64(img)}},
    ]}, "finishReason": "STOP"}]}


def _editor(fake, monkeypatch, **kw) -> GeminiEditor:
    monkeypatch.setenv("GEMINI_API_KEY", "test-key")
    monkeypatch.setenv("IMENGINE_GEMINI_BASE_URL", fake.url)
    monkeypatch.setenv("IMENGINE_GEMINI_MODEL", MODEL)
    cfg = dict(initial_delay_s=0.01, max_delay_s=0.02, jitter=0.0, timeout_s=10.0)
    cfg.update(kw)
    return GeminiEditor(GeminiConfig(**cfg))


def test_sends_model_prompt_and_inline_png(fake, monkeypatch):
    r = _Rendered()
    edited = (255 - r.rgb).astype(np.uint8)
    fake.answers = [_image_answer(edited)]
    out = _editor(fake, monkeypatch).edit(r, PROMPT, np.random.default_rng(0))
    assert np.array_equal(out.image, edited)
    assert out.provenance["model"] == MODEL and not out.provenance["resized"]
    assert out.sidecar == {}
    (req,) = fake.requests
    assert f"/models/{MODEL}:generateContent" in req["path"]
    assert req["headers"].get("x-goog-api-key") == "test-key"
    parts = req["json"]["contents"][0]["parts"]
    texts = [p["text"] for p in parts if "text" in p]
    images = [p["inlineData"] for p in parts if "inlineData" in p]
    assert texts == [PROMPT]
    assert len(images) == 1
    # The JSON API accepts both spellings; the client sends snake case for this field.
    assert images[0].get("mimeType", images[0].get("mime_type")) == "image/png"
    assert np.array_equal(decode_image(_b64decode(images[0]["data"])), r.rgb)
    assert "IMAGE" in req["json"]["generationConfig"]["responseModalities"]


def test_retries_429_then_succeeds(fake, monkeypatch):
    r = _Rendered()
    fake.answers = [
        (429, {"error": {"code": 429, "message": "quota", "status": "RESOURCE_EXHAUSTED"}}),
        (503, {"error": {"code": 503, "message": "busy", "status": "UNAVAILABLE"}}),
        _image_answer(r.rgb),
    ]
    out = _editor(fake, monkeypatch, attempts=4).edit(r, PROMPT, np.random.default_rng(0))
    assert len(fake.requests) == 3 and np.array_equal(out.image, r.rgb)


def test_gives_up_after_the_configured_attempts(fake, monkeypatch):
    fake.answers = [(429, {"error": {"code": 429, "message": "quota", "status": "RESOURCE_EXHAUSTED"}})] * 5
    with pytest.raises(EditError, match="HTTP 429"):
        _editor(fake, monkeypatch, attempts=2).edit(_Rendered(), PROMPT, np.random.default_rng(0))
    assert len(fake.requests) == 2


def test_client_errors_are_not_retried(fake, monkeypatch):
    fake.answers = [(400, {"error": {"code": 400, "message": "bad image", "status": "INVALID_ARGUMENT"}})]
    with pytest.raises(EditError, match="HTTP 400"):
        _editor(fake, monkeypatch).edit(_Rendered(), PROMPT, np.random.default_rng(0))
    assert len(fake.requests) == 1


def test_missing_key(monkeypatch):
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    monkeypatch.delenv("GOOGLE_API_KEY", raising=False)
    with pytest.raises(EditError, match="API key"):
        GeminiEditor(GeminiConfig())


def test_blocked_request(fake, monkeypatch):
    fake.answers = [(200, {"promptFeedback": {"blockReason": "SAFETY", "blockReasonMessage": "not allowed"}})]
    with pytest.raises(EditError, match="blocked.*SAFETY"):
        _editor(fake, monkeypatch).edit(_Rendered(), PROMPT, np.random.default_rng(0))


def test_no_image_in_answer(fake, monkeypatch):
    fake.answers = [(200, {"candidates": [{"content": {"role": "model", "parts": [{"text": "I cannot do that."}]},
                                           "finishReason": "STOP"}]})]
    with pytest.raises(EditError, match="no image.*cannot do that"):
        _editor(fake, monkeypatch).edit(_Rendered(), PROMPT, np.random.default_rng(0))


def test_other_size_is_resized_back_or_rejected(fake, monkeypatch):
    r = _Rendered()
    big = cv2.resize(r.rgb, (2 * W, 2 * H), interpolation=cv2.INTER_NEAREST)
    fake.answers = [_image_answer(big)]
    out = _editor(fake, monkeypatch).edit(r, PROMPT, np.random.default_rng(0))
    assert out.image.shape == (H, W, 3)
    assert out.provenance["resized"] and out.provenance["returned_size"] == [2 * W, 2 * H]
    assert np.abs(out.image.astype(int) - r.rgb.astype(int)).mean() < 1.0
    fake.answers = [_image_answer(big)]
    with pytest.raises(EditError, match="reject"):
        _editor(fake, monkeypatch, on_size_mismatch="reject").edit(r, PROMPT, np.random.default_rng(0))


def test_settings_fall_back_to_defaults(monkeypatch):
    monkeypatch.delenv("GEMINI_API_KEY", raising=False)
    monkeypatch.setenv("GOOGLE_API_KEY", "k2")
    monkeypatch.delenv("IMENGINE_GEMINI_MODEL", raising=False)
    monkeypatch.delenv("IMENGINE_GEMINI_BASE_URL", raising=False)
    ed = GeminiEditor(GeminiConfig())
    assert ed.model == DEFAULT_GEMINI_MODEL and ed.base_url is None


def test_fit_to_resolution_rejects_non_images():
    with pytest.raises(EditError, match="uint8"):
        fit_to_resolution(np.zeros((4, 4, 3), dtype=np.float32), 4, 4)
