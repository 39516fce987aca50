"""The job viewer in a real browser: headless Chromium loads the page of a finished demo job, the DOM shows the
job's box and its stage list, the pictures and the 3D view render, a screenshot lands in var/viewer/, and any
console error fails the test. Against a secure-mode stack (secrets from `make secrets`, as Compose mounts them)
the page first asks for the API key, then does all of that with every request carrying it: the event stream,
the pictures, the trace, the 3D clouds and the downloads.

Needs Debian's `chromium` and `chromium-driver`; `make test` installs them (`make browser`). Without them this
test skips, saying so.
"""

from __future__ import annotations

import io
import json
import shutil
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from PIL import Image

from tests.utils.stack import REPO, DemoStack

pytestmark = pytest.mark.e2e
SHOTS = REPO / "var" / "viewer"


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    chromium, driver_bin = shutil.which("chromium"), shutil.which("chromedriver")
    if not (chromium and driver_bin):
        pytest.skip("headless Chromium is not installed: run `make browser` (apt-get install chromium chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1400,3000",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars"):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=driver_bin), options=options)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


def _console_errors(driver: object) -> list[str]:
    return [f"{e['level']}: {e['message']}" for e in driver.get_log("browser") if e["level"] == "SEVERE"]  # type: ignore[attr-defined]


def _auth(stack: DemoStack) -> dict[str, str]:
    return {"Authorization": f"Bearer {stack.api_key}"} if stack.api_key else {}


def _stage_events(stack: DemoStack) -> list[str]:
    text = httpx.get(f"{stack.url}/v1/jobs/{stack.job_id}/events", headers=_auth(stack), timeout=30).text
    events = [json.loads(line[6:]) for line in text.splitlines() if line.startswith("data: ")]
    return [e["stage"] for e in events if e["type"] == "stage" and "progress" in e["data"]]


def _wait_ready(driver: object) -> str:
    """The page's `data-ready` once set: "true" (all drawn), "key" (asks for a key), "error", or "timeout"."""
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    try:
        return str(WebDriverWait(driver, 90).until(
            lambda d: d.find_element(By.TAG_NAME, "body").get_attribute("data-ready")))
    except TimeoutException:
        return "timeout"


def _enter_key(driver: object, key: str) -> None:
    """Type the key into the form a 401 brought up; the page stores it for this tab and reloads."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions
    from selenium.webdriver.support.ui import WebDriverWait

    old_body = driver.find_element(By.TAG_NAME, "body")  # type: ignore[attr-defined]
    driver.find_element(By.ID, "api-key").send_keys(key)  # type: ignore[attr-defined]
    driver.find_element(By.CSS_SELECTOR, "#api-key-form button").click()  # type: ignore[attr-defined]
    WebDriverWait(driver, 30).until(expected_conditions.staleness_of(old_body))


def _open(driver: object, stack: DemoStack, path: str) -> str:
    """Load `path`; on a secure stack answer the key form (the only console errors allowed: the 401s)."""
    driver.get(f"{stack.url}{path}")  # type: ignore[attr-defined]
    ready = _wait_ready(driver)
    if stack.api_key is None:
        return ready
    assert ready == "key", "a secure-mode API must make the page ask for a key"
    SHOTS.mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(SHOTS / "job_page_key.png"))  # type: ignore[attr-defined]
    refused = _console_errors(driver)
    assert refused and all("401" in e for e in refused), refused
    _enter_key(driver, stack.api_key)
    return _wait_ready(driver)


# Clicks a download link and reads back what the page saved (the blob's size), without a download folder.
DOWNLOAD_JS = """
const [selector, done] = arguments;
const click = HTMLAnchorElement.prototype.click;
HTMLAnchorElement.prototype.click = function () {
  HTMLAnchorElement.prototype.click = click;
  fetch(this.href).then((r) => r.blob()).then((b) => done({ name: this.download, size: b.size }),
                                              (e) => done({ error: String(e) }));
};
document.querySelector(selector).dispatchEvent(new MouseEvent('click', { bubbles: true, cancelable: true }));
"""


@pytest.mark.parametrize("mode", ["open", "secure"])
def test_job_page_shows_box_stages_pictures_and_3d_without_console_errors(
    browser: object, mode: str, request: pytest.FixtureRequest
) -> None:
    from selenium.webdriver.common.by import By

    stack: DemoStack = request.getfixturevalue("demo_stack" if mode == "open" else "secure_demo_stack")
    driver = browser
    job = httpx.get(f"{stack.url}/v1/jobs/{stack.job_id}", headers=_auth(stack), timeout=30).json()
    ready = _open(driver, stack, job["links"]["viewer"])
    SHOTS.mkdir(parents=True, exist_ok=True)
    driver.save_screenshot(str(SHOTS / ("job_page.png" if mode == "open" else "job_page_secure.png")))  # type: ignore[attr-defined]
    errors = _console_errors(driver)
    message = driver.find_element(By.ID, "message").text  # type: ignore[attr-defined]
    assert not errors, errors
    assert ready == "true", message

    def text(element_id: str) -> str:
        return str(driver.find_element(By.ID, element_id).text)  # type: ignore[attr-defined]

    box = job["result"]["aabb"]
    assert [float(v) for v in text("box-center").split(",")] == pytest.approx(box["center"], abs=1e-3)
    assert [float(v) for v in text("box-size").split(",")] == pytest.approx(box["size"], abs=1e-3)
    assert float(text("confidence")) == pytest.approx(job["result"]["confidence"], abs=1e-3)
    stages = [li.get_attribute("data-stage") for li in driver.find_elements(By.CSS_SELECTOR, "#stages li")]  # type: ignore[attr-defined]
    assert stages == _stage_events(stack) and {"parse", "ste", "mge", "bbox"} <= set(stages)
    assert text("status") == "succeeded"
    for figure in ("marks-view", "reference-view", "box-views"):
        width = driver.execute_script(  # type: ignore[attr-defined]
            f"return document.querySelector('#{figure} img')?.naturalWidth ?? 0")
        assert width > 0, f"{figure} picture did not load"
    trace_rows = driver.find_elements(By.CSS_SELECTOR, "#trace tbody tr")  # type: ignore[attr-defined]
    assert len(trace_rows) == len(job["result"]["stages_run"]) and "Step" in trace_rows[0].text
    assert driver.find_elements(By.CSS_SELECTOR, "#artifacts a")  # type: ignore[attr-defined]
    assert "VLM calls" in text("accounting")
    view = driver.find_element(By.ID, "scene3d")  # type: ignore[attr-defined]
    assert int(view.get_attribute("data-points")) > job["result"]["num_points"]
    pixels = np.asarray(Image.open(io.BytesIO(view.screenshot_as_png)).convert("RGB"), dtype=np.float32)
    assert pixels.std() > 10, "the 3D view drew nothing"
    green = (pixels[..., 1] > 150) & (pixels[..., 0] < 100) & (pixels[..., 2] < 100)
    assert green.sum() > 50, "the box's green edges are not in the 3D view"
    expected = httpx.get(f"{stack.url}{job['links']['exports']['box.ply']}", headers=_auth(stack), timeout=30)
    saved = driver.execute_async_script(DOWNLOAD_JS, "#exports a:nth-of-type(2)")  # type: ignore[attr-defined]
    assert saved == {"name": f"{job['job_id']}_box.ply", "size": len(expected.content)}, saved
    assert not _console_errors(driver)


@pytest.mark.parametrize("mode", ["open", "secure"])
def test_jobs_page_lists_the_job_live(browser: object, mode: str, request: pytest.FixtureRequest) -> None:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    stack: DemoStack = request.getfixturevalue("demo_stack" if mode == "open" else "secure_demo_stack")
    driver = browser
    driver.get(f"{stack.url}/viewer")  # type: ignore[attr-defined]
    if stack.api_key is not None:
        driver.execute_script("sessionStorage.removeItem('tab.apiKey')")  # type: ignore[attr-defined]
        driver.refresh()  # type: ignore[attr-defined]
        WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "api-key"))
        assert all("401" in e for e in _console_errors(driver))
        _enter_key(driver, stack.api_key)
    row = WebDriverWait(driver, 30).until(
        lambda d: d.find_elements(By.CSS_SELECTOR, f"tr[data-job='{stack.job_id}']"))
    assert "succeeded" in row[0].text
    driver.save_screenshot(str(SHOTS / ("jobs_page.png" if mode == "open" else "jobs_page_secure.png")))  # type: ignore[attr-defined]
    assert not _console_errors(driver)
    if mode == "secure":
        # The key lives in this tab's sessionStorage; forgetting it brings the key form back.
        driver.find_element(By.ID, "forget-key").click()  # type: ignore[attr-defined]
        WebDriverWait(driver, 30).until(lambda d: d.find_elements(By.ID, "api-key"))
        assert driver.execute_script("return sessionStorage.getItem('tab.apiKey')") is None  # type: ignore[attr-defined]
