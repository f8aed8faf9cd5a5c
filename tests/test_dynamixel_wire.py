"""The loop's own Dynamixel packets (hal.dynamixel_wire) byte for byte, against packets
written out by hand from the ROBOTIS e-manual's rules and examples."""
import dynamixel_sdk.robotis_def as sdk

from polypod.hal import dynamixel_port
from polypod.hal.dynamixel_wire import GoalFrame, crc16, read_request1, take_status1


def test_the_crc_is_protocol_2s():
    # the e-manual's Protocol 2.0 ping of ID 1: FF FF FD 00 01 03 00 01, CRC 0x4E19
    assert crc16(bytes([0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01])) == 0x4E19


def test_a_1_0_read_request_is_the_e_manuals():
    # the AX-12 manual's example: read the internal temperature (0x2B, 1 byte) of ID 1
    assert read_request1(1, 0x2B, 1) == bytes([0xFF, 0xFF, 0x01, 0x04, 0x02, 0x2B, 0x01, 0xCC])


def test_a_goal_frame_is_both_sync_writes_back_to_back():
    frame = GoalFrame([(1, 30, 2, [1, 2]), (2, 116, 4, [3])])
    buf = frame.buf
    buf[frame.slot[1, 0]:frame.slot[1, 0] + 2] = bytes([0x00, 0x02])     # ID 1: 512
    buf[frame.slot[1, 1]:frame.slot[1, 1] + 2] = bytes([0xFF, 0x03])     # ID 2: 1023
    buf[frame.slot[2, 0]:frame.slot[2, 0] + 2] = bytes([0x00, 0x08])     # ID 3: 2048
    assert frame.seal() is frame.buf            # nothing to stuff: the buffer itself goes
    # 1.0: FF FF FE LEN=(2+1)*2+4=10 83 1E 02 | 01 00 02 | 02 FF 03 | checksum
    p1 = [0xFF, 0xFF, 0xFE, 0x0A, 0x83, 0x1E, 0x02, 0x01, 0x00, 0x02, 0x02, 0xFF, 0x03]
    p1.append(~sum(p1[2:]) & 0xFF)          # 0xFE+0x0A+...+0x03 = 0x2B2: checksum ~0xB2 = 0x4D
    assert p1[-1] == 0x4D
    # 2.0: FF FF FD 00 FE LEN=(4+1)+7=12 00 83 74 00 04 00 | 03 00 08 00 00 | CRC
    p2 = [0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0C, 0x00, 0x83, 0x74, 0x00, 0x04, 0x00, 0x03, 0x00, 0x08, 0x00, 0x00]
    crc = crc16(bytes(p2))
    assert bytes(buf) == bytes(p1 + p2 + [crc & 0xFF, crc >> 8])


def test_a_value_that_needs_byte_stuffing_goes_stuffed():
    frame = GoalFrame([(2, 116, 4, [1])])
    at = frame.slot[2, 0]
    frame.buf[at:at + 4] = bytes([0xFF, 0xFF, 0xFD, 0x00])
    # the body 83 74 00 04 00 01 FF FF FD 00 becomes ... 01 FF FF FD FD 00: length 12 + 1 = 13
    body = [0xFF, 0xFF, 0xFD, 0x00, 0xFE, 0x0D, 0x00, 0x83, 0x74, 0x00, 0x04, 0x00, 0x01, 0xFF, 0xFF, 0xFD, 0xFD, 0x00]
    crc = crc16(bytes(body))
    assert bytes(frame.seal()) == bytes(body + [crc & 0xFF, crc >> 8])


def status1(dxl_id, error, data):
    body = [dxl_id, len(data) + 2, error, *data]
    return bytes([0xFF, 0xFF, *body, ~sum(body) & 0xFF])


def test_a_status_packet_is_found_past_noise_and_another_servos_late_reply():
    mine = status1(5, 0x00, [0x00, 0x02])
    buf = bytearray(b"\x13\x37\xff" + status1(9, 0, [1, 2]) + mine)
    assert take_status1(buf, 5) == ("ok", mine) and buf == b""


def test_a_status_packet_waits_for_its_bytes_and_a_bad_checksum_is_corrupt():
    mine = status1(5, 0x00, [0x00, 0x02])
    buf = bytearray(mine[:6])
    assert take_status1(buf, 5) == ("more", None)
    buf += mine[6:-1] + bytes([mine[-1] ^ 0xFF])
    assert take_status1(buf, 5) == ("corrupt", None)


def test_an_impossible_header_is_slid_past():
    mine = status1(5, 0x00, [0x00, 0x02])
    buf = bytearray(b"\xff\xff\xfe" + mine)          # ID 0xFE never answers: not a status header
    assert take_status1(buf, 5) == ("ok", mine)


def test_the_result_codes_are_the_sdks():
    assert (dynamixel_port.COMM_SUCCESS, dynamixel_port.COMM_TX_FAIL, dynamixel_port.COMM_RX_TIMEOUT,
            dynamixel_port.COMM_RX_CORRUPT) == (sdk.COMM_SUCCESS, sdk.COMM_TX_FAIL, sdk.COMM_RX_TIMEOUT,
                                                sdk.COMM_RX_CORRUPT)
