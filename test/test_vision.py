"""Specification of the tip-marker vision library (flexarm_ros.vision), as Given/When/Then tests."""

import dataclasses
import array

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flexarm_ros.parameters import preset
from flexarm_ros.vision import (
    CameraModel,
    ImageError,
    image_from_buffer,
    marker_distance_m,
    render_marker,
    track_marker,
)

RIG = preset("rig")
DISTANCE_M = marker_distance_m(RIG)
CAMERA = CameraModel.from_config(RIG.camera, DISTANCE_M)
NOISE = RIG.camera.noise_std  # the rig's default, 2 grey levels


def _error_px(camera, w, measurement):
    return measurement.u_px - camera.deflection_to_pixel(w)


# --------------------------------------------------------------------------- geometry


def test_given_the_rig_config_then_the_camera_model_carries_its_numbers():
    assert (CAMERA.width_px, CAMERA.height_px, CAMERA.focal_length_px) == (640, 480, 600.0)
    assert (CAMERA.cx_px, CAMERA.cy_px) == (319.5, 239.5)  # image centre, pixel centres at integers
    assert CAMERA.marker_radius_px == pytest.approx(600.0 * 0.004 / DISTANCE_M)


def test_given_a_deflection_when_projected_then_the_pinhole_law_holds_and_plus_w_is_plus_u():
    w = 0.01
    assert CAMERA.deflection_to_pixel(0.0) == CAMERA.cx_px
    assert CAMERA.deflection_to_pixel(w) == pytest.approx(CAMERA.cx_px + 600.0 * w / DISTANCE_M)
    assert CAMERA.deflection_to_pixel(w) > CAMERA.cx_px > CAMERA.deflection_to_pixel(-w)


@pytest.mark.parametrize("w", [-0.5, -0.0123, 0.0, 1e-6, 0.0456, 0.5])
def test_given_a_deflection_when_projected_and_back_projected_then_it_is_recovered(w):
    assert CAMERA.pixel_to_deflection(CAMERA.deflection_to_pixel(w)) == pytest.approx(w, abs=1e-15)


def test_given_a_principal_point_when_stated_then_it_replaces_the_image_centre():
    camera = CameraModel.from_config(RIG.camera, DISTANCE_M, cx_px=300.0, cy_px=250.0)
    assert camera.deflection_to_pixel(0.0) == 300.0 and camera.cy_px == 250.0


def test_given_a_non_positive_distance_when_building_the_model_then_it_is_refused():
    with pytest.raises(ValueError, match="marker_distance_m"):
        CameraModel.from_config(RIG.camera, 0.0)


# --------------------------------------------------------------------------- rendering


def test_given_a_deflection_when_rendered_then_a_mono8_frame_shows_a_bright_disc_on_a_dark_ground():
    frame = render_marker(CAMERA, 0.0, NOISE, np.random.default_rng(0))
    assert frame.shape == (480, 640) and frame.dtype == np.uint8
    assert abs(float(np.median(frame)) - 20.0) <= 1.0
    row, col = np.unravel_index(np.argmax(frame), frame.shape)
    assert frame[row, col] >= 220 and abs(col - CAMERA.cx_px) <= 1 and abs(row - CAMERA.cy_px) <= 1


def test_given_the_same_seed_when_rendering_then_the_frames_are_identical():
    a = [render_marker(CAMERA, w, NOISE, np.random.default_rng(7)) for w in (0.01, 0.01)]
    assert np.array_equal(a[0], a[1])


def test_given_noise_when_no_rng_is_given_then_rendering_is_refused_but_noise_free_needs_none():
    with pytest.raises(ValueError, match="rng"):
        render_marker(CAMERA, 0.0, NOISE, None)
    assert render_marker(CAMERA, 0.0, 0.0, None).max() >= 220


# --------------------------------------------------------------------------- tracking


def test_given_many_deflections_in_view_when_rendered_and_tracked_then_rms_error_is_at_most_005_px():
    rng = np.random.default_rng(2024)
    lo, hi = CAMERA.trackable_deflection_m
    deflections = np.concatenate((rng.uniform(lo, hi, 300), rng.uniform(-0.02, 0.02, 100)))
    errors, rows, previous = [], [], None
    for w in deflections:
        m = track_marker(render_marker(CAMERA, w, NOISE, rng), CAMERA, previous)
        assert m is not None, f"marker at w={w} not found"
        assert m.deflection_m == pytest.approx(CAMERA.pixel_to_deflection(m.u_px))
        assert m.contrast > 150
        errors.append(_error_px(CAMERA, w, m))
        rows.append(m.v_px - CAMERA.cy_px)
        previous = m.u_px
    errors = np.array(errors)
    assert np.sqrt(np.mean(errors**2)) <= 0.05
    assert abs(errors.mean()) <= 0.01  # no bias
    assert np.sqrt(np.mean(np.square(rows))) <= 0.05


def test_given_a_blank_noisy_frame_when_tracked_then_there_is_no_detection():
    for seed, noise in [(1, NOISE), (2, NOISE), (3, 5.0), (4, 8.0)]:
        blank = render_marker(CAMERA, 10.0, noise, np.random.default_rng(seed))  # marker far out of view
        assert blank.max() < 100
        assert track_marker(blank, CAMERA) is None
        assert track_marker(blank, CAMERA, previous_u_px=320.0) is None


def test_given_the_marker_leaving_the_field_of_view_when_tracked_then_it_is_reported_until_it_touches_the_edge():
    rng = np.random.default_rng(5)
    margin = CAMERA.tracking_margin_px
    inside = CAMERA.pixel_to_deflection(CAMERA.width_px - 1 - margin)
    assert track_marker(render_marker(CAMERA, inside, NOISE, rng), CAMERA) is not None
    # from the disc reaching the image's last column until it has left entirely
    for u in np.linspace(CAMERA.width_px - 1 - CAMERA.marker_radius_px, CAMERA.width_px + 3.0, 12):
        frame = render_marker(CAMERA, CAMERA.pixel_to_deflection(u), NOISE, rng)
        assert track_marker(frame, CAMERA, previous_u_px=u) is None, f"u={u}: a clipped marker must not be measured"
    for u in (-3.0, 0.5, CAMERA.marker_radius_px):  # and on the other side
        frame = render_marker(CAMERA, CAMERA.pixel_to_deflection(u), NOISE, rng)
        assert track_marker(frame, CAMERA) is None


def test_given_a_hot_pixel_brighter_than_the_marker_when_tracked_then_the_marker_is_still_found():
    rng = np.random.default_rng(6)
    w = 0.05
    frame = render_marker(CAMERA, w, NOISE, rng)
    frame[100, 100] = 255
    frame[400, 20] = 255
    m = track_marker(frame, CAMERA)
    assert m is not None and abs(_error_px(CAMERA, w, m)) < 0.1


def test_given_a_stale_previous_position_when_tracked_then_the_whole_frame_is_searched():
    w = -0.2
    frame = render_marker(CAMERA, w, NOISE, np.random.default_rng(8))
    m = track_marker(frame, CAMERA, previous_u_px=CAMERA.deflection_to_pixel(0.3))
    assert m is not None and abs(_error_px(CAMERA, w, m)) < 0.1


def test_given_a_blob_larger_than_the_marker_when_tracked_then_there_is_no_detection():
    frame = render_marker(CAMERA, 10.0, NOISE, np.random.default_rng(9))
    frame[200:230, 300:330] = 230  # a lit object, not the 2-px marker
    assert track_marker(frame, CAMERA) is None


def test_given_an_image_of_the_wrong_size_or_type_when_tracked_then_it_is_refused():
    with pytest.raises(ImageError, match="320x240"):
        track_marker(np.zeros((240, 320), np.uint8), CAMERA)
    with pytest.raises(ImageError, match="uint8"):
        track_marker(np.zeros((480, 640), np.float32), CAMERA)


@settings(max_examples=60, deadline=None)
@given(
    w0=st.floats(min_value=-0.5, max_value=0.5),
    shift_px=st.floats(min_value=-60.0, max_value=60.0),
)
def test_property_tracking_is_translation_equivariant(w0, shift_px):
    # Given a marker at w0 and the same marker moved by shift_px pixels' worth of deflection
    w1 = w0 + shift_px * CAMERA.metres_per_px
    lo, hi = CAMERA.trackable_deflection_m
    assume(lo < w1 < hi)  # a marker moved out of the trackable field is (rightly) not tracked: tested above
    # When both noise-free frames are tracked
    a = track_marker(render_marker(CAMERA, w0, 0.0, None), CAMERA)
    b = track_marker(render_marker(CAMERA, w1, 0.0, None), CAMERA)
    # Then the measured centre moves by the same number of pixels (up to pixel-locking, < 0.01 px each)
    assert a is not None and b is not None
    assert b.u_px - a.u_px == pytest.approx(shift_px, abs=0.02)
    assert b.v_px == pytest.approx(a.v_px, abs=1e-6)


# --------------------------------------------------------------------------- ROS image buffers


def test_given_a_padded_mono8_buffer_when_wrapped_then_the_view_drops_the_padding_without_copying():
    height, width, step = 3, 4, 6
    data = bytearray(range(step * height))
    image = image_from_buffer("mono8", height, width, step, data)
    assert image.shape == (3, 4) and image.dtype == np.uint8
    assert image[1].tolist() == [6, 7, 8, 9]
    assert np.shares_memory(image, np.frombuffer(data, np.uint8))


@pytest.mark.parametrize("kind", [bytes, bytearray, memoryview, lambda b: array.array("B", b)])
def test_given_any_bytes_like_data_when_wrapped_then_it_is_accepted(kind):
    image = image_from_buffer("mono8", 2, 2, 2, kind(bytes([1, 2, 3, 4])))
    assert image.tolist() == [[1, 2], [3, 4]]


def test_given_a_rendered_frame_as_a_message_buffer_when_wrapped_and_tracked_then_the_marker_is_found():
    frame = render_marker(CAMERA, 0.02, NOISE, np.random.default_rng(10))
    image = image_from_buffer("mono8", 480, 640, 640, array.array("B", frame.tobytes()))
    m = track_marker(image, CAMERA)
    assert m is not None and abs(_error_px(CAMERA, 0.02, m)) < 0.1


def test_given_a_truncated_buffer_when_wrapped_then_the_error_names_expected_and_actual_sizes():
    with pytest.raises(ImageError, match=r"truncated.*1200 bytes, got 1199"):
        image_from_buffer("mono8", 30, 40, 40, bytes(1199))


def test_given_a_buffer_too_long_when_wrapped_then_it_is_refused():
    with pytest.raises(ImageError, match=r"too long.*1200 bytes, got 1201"):
        image_from_buffer("mono8", 30, 40, 40, bytes(1201))


@pytest.mark.parametrize("encoding", ["rgb8", "mono16", "bgr8", "MONO8"])
def test_given_another_encoding_when_wrapped_then_the_error_names_it(encoding):
    with pytest.raises(ImageError, match=f"'{encoding}'.*only 'mono8'"):
        image_from_buffer(encoding, 30, 40, 40, bytes(1200))


def test_given_a_step_shorter_than_the_width_when_wrapped_then_the_error_names_both():
    with pytest.raises(ImageError, match="step 39 .*width 40"):
        image_from_buffer("mono8", 30, 40, 39, bytes(39 * 30))


@pytest.mark.parametrize("height, width", [(0, 40), (30, 0)])
def test_given_a_zero_size_image_when_wrapped_then_it_is_refused(height, width):
    with pytest.raises(ImageError, match="zero-size"):
        image_from_buffer("mono8", height, width, 40, b"")


def test_given_data_that_is_not_a_buffer_when_wrapped_then_it_is_refused():
    with pytest.raises(ImageError, match="bytes-like"):
        image_from_buffer("mono8", 1, 2, 2, [1, 2])


def test_given_a_camera_mounted_the_other_way_round_when_tracked_then_the_deflection_keeps_its_sign():
    """The image axis flips with the mounting; the measured w must not."""
    flipped = dataclasses.replace(CAMERA, u_sign=-1)
    image = render_marker(flipped, 0.05, 0.0, None)
    found = track_marker(image, flipped)
    assert found is not None and found.u_px < flipped.cx_px  # the marker moved left in the image
    assert found.deflection_m == pytest.approx(0.05, abs=1e-4)
