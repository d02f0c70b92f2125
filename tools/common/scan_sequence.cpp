#include "scan_sequence.hpp"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <map>

#include "dslo/error.hpp"
#include "kitti_io.hpp"

namespace fs = std::filesystem;

namespace dslo::tools {

const char* extension(ScanFormat format) noexcept {
  switch (format) {
    case ScanFormat::kBin:
      return ".bin";
    case ScanFormat::kPcd:
      return ".pcd";
    case ScanFormat::kPly:
      return ".ply";
  }
  return "";
}

bool scan_format_of(const std::string& path, ScanFormat& format) {
  std::string ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  for (ScanFormat f : {ScanFormat::kBin, ScanFormat::kPcd, ScanFormat::kPly}) {
    if (ext == extension(f)) {
      format = f;
      return true;
    }
  }
  return false;
}

bool natural_less(const std::string& a, const std::string& b) {
  auto is_digit = [](char c) { return c >= '0' && c <= '9'; };
  std::size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    if (is_digit(a[i]) && is_digit(b[j])) {
      std::size_t i_end = i, j_end = j;
      while (i_end < a.size() && is_digit(a[i_end])) ++i_end;
      while (j_end < b.size() && is_digit(b[j_end])) ++j_end;
      // Compare the runs by value without converting (a run may exceed 64 bits): strip the
      // leading zeros, then the longer run is larger, then the digits decide.
      std::size_t i_lead = i, j_lead = j;
      while (i_lead + 1 < i_end && a[i_lead] == '0') ++i_lead;
      while (j_lead + 1 < j_end && b[j_lead] == '0') ++j_lead;
      const std::size_t i_len = i_end - i_lead, j_len = j_end - j_lead;
      if (i_len != j_len) return i_len < j_len;
      const int c = a.compare(i_lead, i_len, b, j_lead, j_len);
      if (c != 0) return c < 0;
      if (i_end - i != j_end - j) return i_end - i < j_end - j;  // "1" before "01": stable
      i = i_end;
      j = j_end;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return a.size() - i < b.size() - j;
}

namespace {

/// The scan files of `folder` by format (regular files with a scan extension; others ignored).
std::map<ScanFormat, std::vector<std::string>> scan_files(const fs::path& folder) {
  std::map<ScanFormat, std::vector<std::string>> by_format;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(folder, ec)) {
    ScanFormat format;
    if (entry.is_regular_file(ec) && scan_format_of(entry.path().string(), format))
      by_format[format].push_back(entry.path().filename().string());
  }
  if (ec) throw Error(folder.string() + ": cannot list (" + ec.message() + ")");
  for (auto& [format, names] : by_format) std::sort(names.begin(), names.end(), natural_less);
  return by_format;
}

/// The one format of a folder's scans; an error naming the counts and a file of each otherwise.
ScanFormat single_format(const fs::path& folder,
                         const std::map<ScanFormat, std::vector<std::string>>& by_format) {
  if (by_format.size() == 1) return by_format.begin()->first;
  std::string counts;
  for (const auto& [format, names] : by_format)
    counts += (counts.empty() ? "" : ", ") + std::to_string(names.size()) + " " +
              extension(format) + " (" + names.front() + ")";
  throw Error(folder.string() + ": scans of more than one format: " + counts +
              "; a sequence is one format: move the others out of the folder");
}

}  // namespace

ScanSequence open_scan_sequence(const std::string& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw Error(dir + ": no such sequence folder");
  ScanSequence seq;
  seq.dir = dir;
  const fs::path velodyne = fs::path(dir) / "velodyne";
  seq.kitti_layout = fs::is_directory(velodyne, ec);
  const fs::path scan_dir = seq.kitti_layout ? velodyne : fs::path(dir);
  seq.scan_dir = scan_dir.string();
  const auto by_format = scan_files(scan_dir);
  if (by_format.empty()) {
    if (seq.kitti_layout)
      throw Error(velodyne.string() + ": no scans (*.bin, *.pcd or *.ply) found");
    throw Error(dir +
                ": no scans: no velodyne/ folder (KITTI layout), and no *.bin, *.pcd or *.ply "
                "files in the folder itself");
  }
  seq.format = single_format(scan_dir, by_format);
  if (seq.kitti_layout) {
    seq.scan_paths = list_numbered_scans(velodyne.string(), extension(seq.format));
  } else {
    // Matched to times.txt by position, in name order (digit runs by value): no numbering is
    // required, since plain folders are usually named by timestamp or by a counter.
    for (const auto& name : by_format.begin()->second)
      seq.scan_paths.push_back((scan_dir / name).string());
  }
  const fs::path calib = fs::path(dir) / "calib.txt";
  if (fs::exists(calib, ec)) {
    seq.calib_path = calib.string();
    seq.T_cam_lidar = read_calib_tr(seq.calib_path);
  }
  seq.timestamps = read_times_for(dir, seq.scan_paths.size());
  return seq;
}

}  // namespace dslo::tools
