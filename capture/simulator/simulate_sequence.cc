#include "capture/simulator/simulate_sequence.h"

#include <fmt/format.h>

#include "capture/sequence.h"

namespace holocap::capture {

Status SimulateSequence(StudioSimulator* simulator, const std::filesystem::path& out,
                        const SimulateSequenceOptions& options) {
  if (options.frames < 1) return InvalidArgumentError(fmt::format("--frames {} must be at least 1", options.frames));
  SequenceInfo info;
  info.name = options.name;
  info.fps = simulator->options().fps;
  info.frame_count = options.frames;
  SequenceWriterOptions writer_options;
  writer_options.color_jpeg = options.color_jpeg;
  writer_options.overwrite = options.overwrite;
  HOLOCAP_ASSIGN_OR_RETURN(std::unique_ptr<SequenceWriter> writer,
                           SequenceWriter::Create(out, info, simulator->rig(), writer_options));
  SimulatedFrame frame;
  for (int64_t f = 0; f < options.frames; ++f) {
    HOLOCAP_RETURN_IF_ERROR(simulator->RenderInto(f, &frame));
    HOLOCAP_RETURN_IF_ERROR(writer->WriteFrameSet(frame.frame_set));
    if (options.ground_truth) HOLOCAP_RETURN_IF_ERROR(writer->WriteGroundTruthMesh(f, frame.ground_truth));
    if (options.progress) options.progress(f + 1, options.frames);
  }
  return writer->Finish();
}

}  // namespace holocap::capture
