"""The generator's bytes for a seed are pinned: SHA-256 of every file (and of the truth) as the
generator wrote them before it was vectorised and spread over processes, the same on one worker or
two; and the vectorised rows are exactly Python's str() of each field, joined."""

from __future__ import annotations

import numpy as np
import pytest
from synth_bytes_cases import write_charger_cases, write_pot_cases, write_study_case

from hopstudy.errors import HopstudyError
from hopstudy.synth.files import FileJob, write_files
from hopstudy.synth.rows import BLOCK_ROWS, IntRows, format_rows

POT_DIGESTS = {
    "pot/clipped-500hz.pot": "85e42fddd5aff15f3dafa33567c19594f5cd1893d19f4bbd5d6754d5646b5e49",
    "pot/demo-like.pot": "d0bad45d48368766cdefc3f94ada0038be6893e5697b86ff9f18aeba3fa1927b",
    "pot/missed-inside.pot": "2a7cb13a37a6ff8d940b0bb31cbf45848bcb4879fe01e8aa1713f2a8f3d1f508",
    "pot/near-zero.pot": "ef6faad6ca70aac7856c3aad14fa8c48c8f6fe3fe678619d49161b3f249264fc",
    "pot/study-damage.pot": "b6008203bcc9da83790b711f09e2ebbda95582ba7065446c4569234219757da6",
    "pot/study-reboot.pot": "4789d7ab28531a53e8f0ff12e72271ff4663bf617eb0132afece8c2504419e84",
    "pot/wrap-reboot.pot": "5d360730e33a5b8a80542f4f89a2bfd4e5f4b9bbaa6c7ff50830dd08c94e9615",
    "truth/clipped-500hz": "f76703fb23ca9ff3c15ca6be99748ef719c55ccdf6698fbd2d91706411846136",
    "truth/demo-like": "ae48b664a4cfc9c2d91e0a05f230f6f01aa8630eca3e29113033bc557265d435",
    "truth/missed-inside": "b9edb65519e047ecc10d9f579946825ebac10c2b61c9b7b97e54c8521069e098",
    "truth/near-zero": "15111bb4aafa92ab09c96b30502b8a73f40e5dbdcfb3b9930a69180c77e48d8a",
    "truth/study-damage": "1e09d3b66240436aaf9fdd83c2e2dd70f2a4fd2ce231a444049700364d914e3a",
    "truth/study-reboot": "80f439b7887c19a2e45f74bc6dc23a646c142ba147e590e34027e58ef1af2924",
    "truth/wrap-reboot": "85a8024ca06f4944097fd29926b130004fc7f4df8f8325a0a2da90a587b693bd",
}


CHARGER_DIGESTS = {
    "ich-0.txt": "dd8e12bb84e8dad8d131d12207d0d5f1ed0d934994fe4c16bcc842a2d0a37ca9 15.399",
    "ich-1.txt": "4f300f8752b445fff994d7a1195a0ade5c8ea5bd3d4cd4bc14026f1a03402b0c 15.402",
    "ich-2.txt": "e62aa0102d16cee4fae8f81569fc63bdf901577913625183d4469963366b31e3 15.401",
    "lv.csv": "15dbe13bc9f6f9790090f4187ab2afc9ee197000269fbc3c54d47fdac5a9f193 15.397",
    "phases.txt": "2af6eb2a45609abc4808b96ee3c7079030e0023fbd9e7d5a334ecbd33fbe6dff 82",
}


STUDY_DIGESTS = {
    "charger/D01-E02[Storage_CH1].txt": "a482b833ebddbde09c9ff5af0eb1b6572af0da905c32107e46539c262e87156e",
    "charger/D01-E04[Storage_CH1].txt": "135db7799d3795fbd3cb719679deb04af78ebc0666c77fa0d084d3cafbe51de2",
    "charger/D01-E05[Storage_CH1].txt": "8fcd26079cbdffa7ee9f93a8540f17d06b197d93104494bccdcd9387458b7e8c",
    "charger/D01-E06[Storage_CH1].txt": "0d1b7d9cf4088ed212ec90fddc57bd735c95d5c8e5d031e7fd6222362be11126",
    "charger/D01-E07[Storage_CH1].txt": "591da75d1c8c430e73631cfab11cdabfc9a3824b4fdf52b653a9a878a36a8cc5",
    "charger/D01-E09.csv": "b29936ccbbef53b7d02b685a44ed24cc9420fc2810228d0e736df1e6911f537f",
    "charger/D01-E10[Storage_CH1].txt": "15bc5f771cdbf529f869381d74a2773c2115893f45f2757926f660369146b3e9",
    "charger/D01-E12[Storage_CH2].txt": "caa0556ef8c5e6a0d05be8cbb3ac41b66841575236aa4ad16560015f5a1f24c7",
    "charger/D02-E01[Storage_CH2].txt": "0bc3bd224fd51565fc10774b94c1a775b3af92fe6de7959c99e4f76bf41de48a",
    "charger/D02-E02[Storage_CH2].txt": "2670a57487e9066913a7046dc8779362887e1324b53052887678b34d2603f2d3",
    "charger/D02-E03[Storage_CH1].txt": "bd1512e037c47966211bf995ae1a05ec35438a2408dbcc0b43327925bb973870",
    "charger/D02-E04[Storage_CH1].txt": "5a7b74e385f7034574d1fa91396d5e7603466852ba34cc8a67588ca21d12372a",
    "charger/D02-E05[Storage_CH2].txt": "3783c7455b1795a01505438e0ea7c7b56beb412e4a27becaaeb740997b995ad9",
    "charger/D02-E06[Storage_CH2].txt": "e698d5539c1bd92abae6ed0f281e259e250b436b4e2ac828b3a3cd24580c4bf2",
    "charger/D02-E07.csv": "be7ff15792ab1c1b8de047c5a9d14553f924a8a5f7de6b3ca87d59c29eaa3bb1",
    "charger/D02-E08.csv": "16a0d7ebcd27210bcf3b0164e43211264e0dbaefce1664839b93494fede465ae",
    "charger/D02-E09.csv": "1b0e7ce0ff08df5242675eacebfad3d0325097f3c862fbbcbd2082b575af5c9a",
    "charger/D02-E12[Storage_CH1].txt": "a1f77c03d903c4994ebc8b8034ce2d84e735d9a3b342d34a4ba570ecb424bb6c",
    "passive.csv": "e4e845908147ea9e613424dd4636e182f390fc977ab23da26490f31d2617ad64",
    "pot/D01-E01.pot": "49ee8ff85b6e9aa743263a965e7a9c0d9358b311a9927460994d08bfb52b711b",
    "pot/D01-E02.pot": "84260dc0d09f840f87632b8e9ebe8cc4161456ac99d68824117f9b108fb30c42",
    "pot/D01-E03.pot": "27adb56a26c3f36e0519ac6aa69b621a323d97f2f97ef67a73bd617bf9bf7512",
    "pot/D01-E04.pot": "9a885ac443f62a84b373169c3780da114296ba82772d57483c8bc7a8f6a536e6",
    "pot/D01-E05.pot": "f4cec52170097bf94ad2b7ab14ce6b68e0e5389b32987020b89ff615e33c168c",
    "pot/D01-E06.pot": "3ecc43f00f92cfad55d9c05c6a1decff4ff7d85f45a27caf42dc206cdfbdc0ca",
    "pot/D01-E07.pot": "8adaba3a954890794e4b3e8abe29e6250e0ac05d1adb451e3637b60441a9223e",
    "pot/D01-E08.pot": "ad4647da07c82a73e6918f74ec1c4f4d2d92bc789975fdadef06dd88bb31c440",
    "pot/D01-E09.pot": "2f928c7be82a0f4760398a449a7ea99166c4a74eceac1a0b0ad299f5e8b82c96",
    "pot/D01-E10.pot": "71025cac47c666b978c2c2ee4802ff072d681d8d07a1a3c2888044aed2900a6b",
    "pot/D01-E11.pot": "dbef67e95b03a193b17b432e4015963a8476f90d900e3f372e4f16ef3860dc4b",
    "pot/D01-E12.pot": "0dabc522e7eb5461efdc3ce6bad28d55812edb327bab9306895ac5b45ab3f3af",
    "pot/D02-E01.pot": "63ade158e9cb422e2219639bed09ece1b23b3d2a3e510d8ceaf5b24fbdb84668",
    "pot/D02-E02.pot": "0bd9a2c80a961b35015c83fc099924ca2fc00c814d9f7f5473db02cc30c70534",
    "pot/D02-E03.pot": "d03b0b28561b578b5af530712e3490b26cc95129e53bc267f94e88420b6fdb2d",
    "pot/D02-E04.pot": "32089d7478753f0cebb927976ab66e7d3f81cdfddccdf6cbacc31d640ccaf8e5",
    "pot/D02-E05.pot": "2219569836aee1ee4fe4eb2b9c6db19b2be3a33229a6444f6cf42c55519297c0",
    "pot/D02-E06.pot": "7d8cebb31ae517ff7566649cf45251092cbb6dbb05798632d2883d416be97e2c",
    "pot/D02-E07.pot": "7bbbde35ec0ef033acc4e81d0d1289f3f492920ac3dde305e24e8edb92f436b4",
    "pot/D02-E08.pot": "d707f18a524dfbff50c94794d954a2e4293d623c3760f5ecd9c94ac14154b85d",
    "pot/D02-E09.pot": "ceb13e8f7816b6f9678e2b99e0b89d38267791a07e99d2aa9efafdba870334da",
    "pot/D02-E10.pot": "d8883c5f91e692f61831d912e602cf96a40cd1a445203ba6054fdcefdd14babd",
    "pot/D02-E11.pot": "b6e83432445b8cc4f008067f6b77dd92baee33116dab52fd7d110a969741acbb",
    "pot/D02-E12.pot": "0c784ec9f1a14818cfb679f9ba47812cb0cec4d24edb627fdcb3d4aa585ff081",
    "sheet.csv": "7736aebcafe0a6c58cf1426c78bd7d7f53fa6a782b681ee7e94dd1dcd388aae6",
    "truth/damaged": (
        "[('D01-E01.pot', 0), ('D01-E02.pot', 5), ('D01-E03.pot', 0), ('D01-E04.pot', 0), "
        "('D01-E05.pot', 0), ('D01-E06.pot', 5), ('D01-E07.pot', 0), ('D01-E08.pot', 0), "
        "('D01-E09.pot', 0), ('D01-E10.pot', 5), ('D01-E11.pot', 0), ('D01-E12.pot', 0), "
        "('D02-E01.pot', 0), ('D02-E02.pot', 5), ('D02-E03.pot', 0), ('D02-E04.pot', 0), "
        "('D02-E05.pot', 0), ('D02-E06.pot', 5), ('D02-E07.pot', 0), ('D02-E08.pot', 0), "
        "('D02-E09.pot', 0), ('D02-E10.pot', 5), ('D02-E11.pot', 0), ('D02-E12.pot', 0)]"
    ),
    "truth/experiments": "553929af3c53dc3d3afe108a2d50d683a8b6fe25fc2a90c5ededf3b1307992ed",
    "truth/passive": "20.215384615384625 5.512087912087912",
    "truth/pots": "97e78e10e40cd9bc7ccfd31c2bb3266ebc0bf8e89b0f7129364de93eeee5e01b",
}


def test_pot_logs_keep_their_bytes_and_truth(tmp_path):
    assert write_pot_cases(tmp_path) == POT_DIGESTS


def test_charger_logs_keep_their_bytes(tmp_path):
    assert write_charger_cases(tmp_path) == CHARGER_DIGESTS


def test_study_keeps_its_bytes_on_one_worker_and_on_two(tmp_path, protocol):
    assert write_study_case(tmp_path / "one", protocol, workers=1) == STUDY_DIGESTS
    assert write_study_case(tmp_path / "two", protocol, workers=2) == STUDY_DIGESTS


def _joined(columns, prefix=b"", seps=None):
    seps = seps or [b","] * (len(columns) - 1) + [b"\n"]
    return b"".join(prefix + b"".join(str(int(v)).encode() + sep for v, sep in zip(row, seps))
                    for row in zip(*columns))


@pytest.mark.parametrize("shape", ["steady", "every-row-changes", "wide", "one-row"])
def test_rows_are_each_field_as_str_joined(shape):
    rng = np.random.default_rng(len(shape))
    n = {"one-row": 1, "steady": 3 * BLOCK_ROWS + 17}.get(shape, 5000)
    i = np.arange(n)
    columns = {
        "steady": [(65530 + i) % 65536, 99_990 + i, np.full(n, 2867), rng.integers(0, 3, n)],
        "every-row-changes": [rng.integers(0, 10 ** rng.integers(1, 10, n)), rng.integers(0, 100, n)],
        "wide": [np.full(n, 4_294_967_295), 10 ** rng.integers(0, 10, n), np.zeros(n, int)],
        "one-row": [np.array([0]), np.array([10])],
    }[shape]
    body, lengths = format_rows(columns)
    assert body == _joined(columns)
    assert lengths.tolist() == [len(line) + 1 for line in body.split(b"\n")[:-1]]
    records = IntRows(lambda a, b: [c[a:b] for c in columns], n, len(columns), prefix=b"$",
                      seps=[b";"] * (len(columns) - 1) + [b";\r\n"])
    assert records.buffer.tobytes() == _joined(columns, b"$", [b";"] * (len(columns) - 1) + [b";\r\n"])
    assert records.row(n - 1) == _joined([c[-1:] for c in columns], b"$", [b";"] * (len(columns) - 1) + [b";\r\n"])


def test_a_failing_file_raises_its_error_from_a_worker(tmp_path):
    good = FileJob("logview", tmp_path / "a.csv", (700,), {"seed": 1})
    bad = FileJob("pot", tmp_path / "b.pot", ("E1",), {"apex_com_m": [], "seed": 1, "duration_s": 20})
    with pytest.raises(HopstudyError, match="at least one jump"):
        write_files([good, bad, good], workers=2)
    with pytest.raises(HopstudyError, match="no writer for 'tape'"):
        write_files([good, FileJob("tape", tmp_path / "c")], workers=2)
    assert write_files([good, good], workers=2) == write_files([good], workers=1) * 2
