"""The bridge's UDP frame format (iso_daq_bridge.protocol, docs/udp_protocol.md), pure."""
import math
import struct

import numpy as np
import pytest

from iso_daq_bridge import protocol


def test_sensor_round_trip_and_byte_layout():
    values = np.array([0.25, -1.5, 9.75])
    data = protocol.encode_sensor(7, 123_456_789, values, session=0xA1B2C3D4,
                                  flags=protocol.FLAG_LOCKSTEP, version=1)
    assert len(data) == 32 + 4 * 3
    # The documented layout, field by field (little-endian).
    assert data[0:4] == b'ISOS'
    assert struct.unpack_from('<H', data, 4)[0] == 1
    assert struct.unpack_from('<H', data, 6)[0] == 1
    assert struct.unpack_from('<I', data, 8)[0] == 0xA1B2C3D4
    assert struct.unpack_from('<H', data, 12)[0] == 3
    assert struct.unpack_from('<Q', data, 16)[0] == 7
    assert struct.unpack_from('<Q', data, 24)[0] == 123_456_789
    assert struct.unpack_from('<3f', data, 32) == (0.25, -1.5, 9.75)
    frame = protocol.decode_sensor(data, 3)
    assert (frame.sequence, frame.timestamp_ns, frame.session, frame.flags) == \
        (7, 123_456_789, 0xA1B2C3D4, protocol.FLAG_LOCKSTEP)
    np.testing.assert_array_equal(frame.values, values)


def test_documented_example_bytes():
    """The example in docs/udp_protocol.md, byte for byte."""
    data = protocol.encode_command(5, [1.0, -0.5], session=1, flags=protocol.FLAG_WATCHDOG
                                   | protocol.FLAG_SAFE, command_counter=9, version=1)
    assert data.hex() == ('49534f43' '0100' '0300' '01000000' '0200' '0000'
                          '0500000000000000' '0900000000000000' '0000803f' '000000bf')


def test_documented_version_2_sensor_example_bytes():
    """docs/udp_protocol.md's version 2 sensor frame with a read-back, byte for byte."""
    data = protocol.encode_sensor(5, 5_000_000, [1.0, -0.5], session=1, version=2,
                                  applied_v=[0.25])
    assert data.hex() == ('49534f53' '0200' '0000' '01000000' '0200' '0100'
                          '0500000000000000' '404b4c0000000000' '0000803f' '000000bf'
                          '0000803e')
    frame = protocol.decode_sensor(data, 2)
    assert (frame.version, frame.sequence, frame.timestamp_ns) == (2, 5, 5_000_000)
    np.testing.assert_array_equal(frame.applied_v, [0.25])


def test_version_1_and_2_frames_are_both_accepted():
    v1 = protocol.decode_sensor(protocol.encode_sensor(3, 0, [1.0, 2.0], version=1), 2)
    v2 = protocol.decode_sensor(protocol.encode_sensor(3, 0, [1.0, 2.0], version=2), 2)
    assert (v1.version, v1.applied_v) == (1, None)
    assert (v2.version, v2.applied_v) == (2, None)     # version 2 without a read-back
    # a v1 frame's reserved field is ignored, not taken for a read-back count
    odd = bytearray(protocol.encode_sensor(3, 0, [1.0, 2.0], version=1))
    odd[14:16] = (4).to_bytes(2, 'little')
    assert protocol.decode_sensor(bytes(odd), 2).applied_v is None
    with pytest.raises(ValueError):
        protocol.encode_sensor(3, 0, [1.0], version=1, applied_v=[0.0])


def test_a_non_finite_read_back_is_refused():
    data = protocol.encode_sensor(1, 0, [0.0, 0.0], version=2, applied_v=[math.nan, 0.0])
    with pytest.raises(protocol.ProtocolError) as err:
        protocol.decode_sensor(data, 2)
    assert err.value.reason == 'non_finite' and 'read-back' in str(err.value)


def test_a_signalling_nan_is_refused_without_a_warning():
    """A signalling NaN (0x7fa00000) used to print numpy's RuntimeWarning on stderr."""
    import warnings
    data = bytearray(protocol.encode_sensor(1, 0, [0.0, 0.0], version=1))
    data[32:36] = bytes.fromhex('0000a07f')
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        with pytest.raises(protocol.ProtocolError) as err:
            protocol.decode_sensor(bytes(data), 2)
    assert err.value.reason == 'non_finite'


def test_command_round_trip_float32():
    volts = np.array([0.1, 0.2, -0.3, 4.0, -5.0, 6.0])
    frame = protocol.decode_command(protocol.encode_command(2**40, volts, 3, 0, 11), 6)
    assert frame.answered_sequence == 2**40 and frame.command_counter == 11
    np.testing.assert_allclose(frame.values, volts, rtol=1e-7)   # float32 on the wire
    assert frame.values.dtype == np.float64


@pytest.mark.parametrize('mutate, reason', [
    (lambda d: d[:20], 'truncated'),
    (lambda d: b'', 'truncated'),
    (lambda d: b'XXXX' + d[4:], 'bad_magic'),
    # a command, not a sensor frame
    (lambda d: protocol.encode_command(1, [0.0] * 4), 'bad_magic'),
    (lambda d: d[:4] + struct.pack('<H', 3) + d[6:], 'wrong_version'),
    (lambda d: d[:4] + struct.pack('<H', 0) + d[6:], 'wrong_version'),
    (lambda d: d[:-4], 'wrong_length'),
    (lambda d: d + b'\0\0', 'wrong_length'),
    (lambda d: protocol.encode_sensor(1, 0, [0.0] * 5), 'wrong_channel_count'),
    (lambda d: protocol.encode_sensor(1, 0, [0.0, math.nan, 0.0, 0.0]), 'non_finite'),
    (lambda d: protocol.encode_sensor(1, 0, [0.0, 0.0, math.inf, 0.0]), 'non_finite'),
])
def test_malformed_sensor_frames_are_refused_with_a_reason(mutate, reason):
    good = protocol.encode_sensor(1, 1000, [0.0, 1.0, 2.0, 3.0])
    assert protocol.decode_sensor(good, 4).sequence == 1
    with pytest.raises(protocol.ProtocolError) as err:
        protocol.decode_sensor(mutate(good), 4)
    assert err.value.reason == reason
    assert reason in protocol.REJECT_REASONS


def test_random_garbage_never_decodes():
    rng = np.random.default_rng(3)
    for _ in range(2000):
        data = rng.bytes(int(rng.integers(0, 120)))
        with pytest.raises(protocol.ProtocolError):
            protocol.decode_sensor(data, 18)


def test_too_many_channels_refused_when_encoding():
    with pytest.raises(ValueError):
        protocol.encode_sensor(0, 0, np.zeros(protocol.MAX_CHANNELS + 1))
    assert len(protocol.encode_sensor(0, 0, np.zeros(protocol.MAX_CHANNELS))) == 1472
