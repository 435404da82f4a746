"""The gemini editor: the real image-editing model over the official google-genai client.

It sends the render as an inline PNG together with the prompt to
``models/{model}:generateContent`` and returns the first image part of the
answer, brought back to the render's resolution. Transient HTTP errors
(408, 429, 5xx) are retried by the client with exponential backoff and jitter.
Model id, API key and endpoint come from ``GeminiConfig`` or the environment
(``IMENGINE_GEMINI_MODEL``; ``GEMINI_API_KEY`` / ``GOOGLE_API_KEY``;
``IMENGINE_GEMINI_BASE_URL``).
"""

from __future__ import annotations

import os
import time

import cv2
import numpy as np

from .config import GeminiConfig
from .protocol import EditedImage, EditError, fit_to_resolution

# "Nano Banana 2", the editor of the paper.
DEFAULT_GEMINI_MODEL = "gemini-3.1-flash-image-preview"
RETRY_STATUS_CODES = (408, 429, 500, 502, 503, 504, 529)


def resolve_settings(config: GeminiConfig) -> dict:
    """Model id, API key and base URL from ``config``, else the environment.

    Raises:
        EditError: no API key in the config nor in ``GEMINI_API_KEY`` / ``GOOGLE_API_KEY``.
    """
    key = config.api_key.get_secret_value() if config.api_key is not None else None
    key = key or os.environ.get("GEMINI_API_KEY") or os.environ.get("GOOGLE_API_KEY")
    if not key:
        raise EditError(
            "gemini editor: no API key; set gemini.api_key in the editor config or GEMINI_API_KEY / GOOGLE_API_KEY"
        )
    model = config.model or os.environ.get("IMENGINE_GEMINI_MODEL") or DEFAULT_GEMINI_MODEL
    base_url = config.base_url or os.environ.get("IMENGINE_GEMINI_BASE_URL") or None
    return {"api_key": key, "model": model, "base_url": base_url}


def encode_png(rgb: np.ndarray) -> bytes:
    """``(H, W, 3) uint8`` RGB as PNG bytes."""
    ok, enc = cv2.imencode(".png", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
    if not ok:
        raise EditError("could not encode the render as PNG")
    return enc.tobytes()


def decode_image(data: bytes) -> np.ndarray:
    """PNG/JPEG/WebP bytes as ``(H, W, 3) uint8`` RGB."""
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise EditError("the image part of the gemini answer could not be decoded")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class GeminiEditor:
    """Editor backend over ``google.genai.Client``.

    Args:
        config: gemini settings; unset fields come from the environment.
    """

    name = "gemini"

    def __init__(self, config: GeminiConfig | None = None):
        from google import genai
        from google.genai import types

        self.config = config or GeminiConfig()
        s = resolve_settings(self.config)
        self.model = s["model"]
        self.base_url = s["base_url"]
        self._types = types
        http = types.HttpOptions(
            base_url=self.base_url,
            timeout=int(self.config.timeout_s * 1000),  # the client takes milliseconds
            retry_options=types.HttpRetryOptions(
                attempts=self.config.attempts,
                initial_delay=self.config.initial_delay_s,
                max_delay=self.config.max_delay_s,
                exp_base=2.0,
                jitter=self.config.jitter,
                http_status_codes=list(RETRY_STATUS_CODES),
            ),
        )
        self._client = genai.Client(api_key=s["api_key"], http_options=http)

    def edit(self, rendered, prompt: str, rng: np.random.Generator) -> EditedImage:
        """Asks the model to edit ``rendered.rgb`` as ``prompt`` says.

        ``rng`` seeds the request (``GenerateContentConfig.seed``) so reruns ask for the same sample.

        Raises:
            EditError: the request failed after retries, was blocked, or returned no image.
        """
        from google.genai import errors

        types = self._types
        rgb = np.asarray(rendered.rgb)
        height, width = rgb.shape[:2]
        seed = int(rng.integers(0, 2**31 - 1))
        contents = [types.Part.from_bytes(data=encode_png(rgb), mime_type="image/png"), prompt]
        gen_config = types.GenerateContentConfig(response_modalities=["TEXT", "IMAGE"], seed=seed)
        t0 = time.perf_counter()
        try:
            response = self._client.models.generate_content(model=self.model, contents=contents, config=gen_config)
        except errors.APIError as e:
            raise EditError(f"gemini request failed with HTTP {e.code}: {e.message or e.status}") from e
        elapsed = time.perf_counter() - t0

        feedback = getattr(response, "prompt_feedback", None)
        if feedback is not None and feedback.block_reason:
            reason = getattr(feedback.block_reason, "value", feedback.block_reason)
            msg = f": {feedback.block_reason_message}" if feedback.block_reason_message else ""
            raise EditError(f"gemini blocked the request ({reason}){msg}")
        image_bytes, mime, texts, finish = None, None, [], None
        for cand in response.candidates or []:
            finish = getattr(cand.finish_reason, "value", cand.finish_reason)
            for part in (cand.content.parts if cand.content and cand.content.parts else []):
                if part.inline_data is not None and part.inline_data.data and image_bytes is None:
                    image_bytes, mime = part.inline_data.data, part.inline_data.mime_type
                elif part.text:
                    texts.append(part.text)
            if image_bytes is not None:
                break
        if image_bytes is None:
            said = f"; it said: {' '.join(texts)[:300]!r}" if texts else ""
            raise EditError(f"gemini returned no image (finish reason {finish}){said}")
        image, fit = fit_to_resolution(decode_image(image_bytes), width, height, self.config.on_size_mismatch)
        provenance = {
            "backend": self.name,
            "model": self.model,
            "base_url": self.base_url,
            "prompt": prompt,
            "seed": seed,
            "mime_type": mime,
            "finish_reason": finish,
            "text": " ".join(texts),
            "seconds": round(elapsed, 3),
            **fit,
        }
        return EditedImage(image=image, provenance=provenance, sidecar={})
