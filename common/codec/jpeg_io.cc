// JPEG validation and decoding through libjpeg(-turbo)'s decompressor.
//
// libjpeg reports fatal errors through error_exit, which must not return: it longjmps back into
// DecodeJpegRows, which keeps only trivially destructible locals. Warnings (corrupt entropy data,
// a premature end of data, for which libjpeg would pad with grey) are counted and make the
// payload fail. A progress monitor caps the number of progressive scans, whose decoding cost is
// otherwise unbounded by the image size.
// jpeglib.h needs size_t and FILE declared first.
// clang-format off
#include <cstddef>
#include <cstdio>
#include <jpeglib.h>
// clang-format on
#ifndef JCS_EXTENSIONS
#error "jpeg_io.cc needs libjpeg-turbo's JCS_EXT_BGR (Debian: libjpeg62-turbo-dev)"
#endif

#include <csetjmp>
#include <cstring>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/codec/internal/codecs.h"

namespace rgbd::codec::internal {
namespace {

constexpr int kMaxScans = 256;

struct JpegErrorState {
  jpeg_error_mgr manager;  // first member: libjpeg passes &manager as cinfo->err
  jmp_buf jump;
  char message[JMSG_LENGTH_MAX] = {0};
  int warnings = 0;
  bool mismatch = false;
};

void OnJpegError(j_common_ptr cinfo) {
  auto* state = reinterpret_cast<JpegErrorState*>(cinfo->err);
  if (state->message[0] == 0) (*cinfo->err->format_message)(cinfo, state->message);
  std::longjmp(state->jump, 1);
}

void OnJpegMessage(j_common_ptr cinfo, int level) {
  if (level >= 0) return;  // trace messages
  auto* state = reinterpret_cast<JpegErrorState*>(cinfo->err);
  if (state->warnings++ == 0) (*cinfo->err->format_message)(cinfo, state->message);
}

void OnJpegProgress(j_common_ptr cinfo) {
  if (cinfo->is_decompressor && reinterpret_cast<j_decompress_ptr>(cinfo)->input_scan_number > kMaxScans) {
    auto* state = reinterpret_cast<JpegErrorState*>(cinfo->err);
    std::snprintf(state->message, sizeof(state->message), "more than %d progressive scans", kMaxScans);
    std::longjmp(state->jump, 1);
  }
}

struct JpegTarget {
  int width = 0;
  int height = 0;
  unsigned char* out = nullptr;          // height rows of width * 3, or null
  unsigned char* scratch_row = nullptr;  // width * 3 bytes, used when out is null
  size_t trailing_bytes = 0;             // set on success: bytes after the EOI marker
};

bool DecodeJpegRows(const unsigned char* data, size_t size, JpegTarget* target, JpegErrorState* errors) {
  jpeg_decompress_struct cinfo;
  std::memset(&cinfo, 0, sizeof(cinfo));
  jpeg_progress_mgr progress;
  cinfo.err = jpeg_std_error(&errors->manager);
  errors->manager.error_exit = OnJpegError;
  errors->manager.emit_message = OnJpegMessage;
  if (setjmp(errors->jump)) {
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  jpeg_create_decompress(&cinfo);
  progress.progress_monitor = OnJpegProgress;
  cinfo.progress = &progress;
  jpeg_mem_src(&cinfo, const_cast<unsigned char*>(data), static_cast<unsigned long>(size));
  if (jpeg_read_header(&cinfo, TRUE) != JPEG_HEADER_OK) {
    std::snprintf(errors->message, sizeof(errors->message), "JPEG has no image");
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  if (cinfo.image_width != static_cast<JDIMENSION>(target->width) ||
      cinfo.image_height != static_cast<JDIMENSION>(target->height) || cinfo.num_components != 3) {
    std::snprintf(errors->message, sizeof(errors->message), "JPEG is %ux%u with %d components, expected %dx%d with 3",
                  cinfo.image_width, cinfo.image_height, cinfo.num_components, target->width, target->height);
    errors->mismatch = true;
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  if (errors->warnings > 0) {
    jpeg_destroy_decompress(&cinfo);
    return false;
  }
  cinfo.out_color_space = JCS_EXT_BGR;
  jpeg_start_decompress(&cinfo);
  const size_t row_bytes = static_cast<size_t>(target->width) * 3;
  while (cinfo.output_scanline < cinfo.output_height) {
    JSAMPROW row = target->out != nullptr ? target->out + cinfo.output_scanline * row_bytes : target->scratch_row;
    if (jpeg_read_scanlines(&cinfo, &row, 1) != 1) {
      std::snprintf(errors->message, sizeof(errors->message), "JPEG decoder stalled");
      jpeg_destroy_decompress(&cinfo);
      return false;
    }
  }
  jpeg_finish_decompress(&cinfo);
  target->trailing_bytes = cinfo.src->bytes_in_buffer;
  jpeg_destroy_decompress(&cinfo);
  return true;
}

}  // namespace

absl::Status DecodeJpegColor(std::string_view bytes, int width, int height, uint8_t* bgr) {
  if (bytes.size() < 3 || static_cast<unsigned char>(bytes[0]) != 0xff ||
      static_cast<unsigned char>(bytes[1]) != 0xd8 || static_cast<unsigned char>(bytes[2]) != 0xff) {
    return absl::DataLossError("payload is not a JPEG (bad SOI marker)");
  }
  std::vector<unsigned char> scratch;
  JpegTarget target;
  target.width = width;
  target.height = height;
  target.out = bgr;
  if (bgr == nullptr) {
    scratch.resize(static_cast<size_t>(width) * 3);
    target.scratch_row = scratch.data();
  }
  JpegErrorState errors;
  if (!DecodeJpegRows(reinterpret_cast<const unsigned char*>(bytes.data()), bytes.size(), &target, &errors)) {
    const std::string message = absl::StrCat("JPEG: ", errors.message);
    return errors.mismatch ? absl::InvalidArgumentError(message) : absl::DataLossError(message);
  }
  if (errors.warnings > 0) {
    return absl::DataLossError(absl::StrCat("JPEG is damaged: ", errors.message));
  }
  if (target.trailing_bytes != 0) {
    return absl::DataLossError(absl::StrCat("JPEG has ", target.trailing_bytes, " bytes after its EOI marker"));
  }
  return absl::OkStatus();
}

}  // namespace rgbd::codec::internal
