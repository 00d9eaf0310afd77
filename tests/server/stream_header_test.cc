// The HCM1 header (docs/stream-protocol.md): byte layout at fixed offsets, round trip, and
// rejection of messages whose header does not describe them.
#include "server/gateway/stream_header.h"

#include <gtest/gtest.h>

#include <random>

#include "support/test_env.h"

namespace holocap::server {
namespace {

uint64_t ReadLe(const std::string& s, size_t offset, size_t bytes) {
  uint64_t v = 0;
  for (size_t i = 0; i < bytes; ++i) v |= uint64_t{static_cast<uint8_t>(s[offset + i])} << (8 * i);
  return v;
}

TEST(StreamHeaderTest, LayoutIsFortyLittleEndianBytesAtDocumentedOffsets) {
  const StreamHeader h{.frame_id = 0x0102030405060708ull,
                       .capture_time_ns = 0x1112131415161718ull,
                       .geometry_bytes = 0x21222324u,
                       .texture_bytes = 0x31323334u,
                       .flags = 0x41424344u};
  const std::string b = EncodeStreamHeader(h);
  ASSERT_EQ(b.size(), 40u);
  EXPECT_EQ(b.substr(0, 4), "HCM1");
  EXPECT_EQ(ReadLe(b, 4, 4), 40u);
  // Little-endian: the lowest byte first.
  EXPECT_EQ(static_cast<uint8_t>(b[8]), 0x08);
  EXPECT_EQ(static_cast<uint8_t>(b[15]), 0x01);
  EXPECT_EQ(ReadLe(b, 8, 8), h.frame_id);
  EXPECT_EQ(ReadLe(b, 16, 8), h.capture_time_ns);
  EXPECT_EQ(ReadLe(b, 24, 4), h.geometry_bytes);
  EXPECT_EQ(ReadLe(b, 28, 4), h.texture_bytes);
  EXPECT_EQ(ReadLe(b, 32, 4), h.flags);
  EXPECT_EQ(ReadLe(b, 36, 4), 0u);
}

TEST(StreamHeaderTest, RoundTripsSeededHeaders) {
  std::mt19937_64 rng(8);
  for (int k = 0; k < 200; ++k) {
    StreamHeader h;
    h.frame_id = rng();
    h.capture_time_ns = rng();
    h.geometry_bytes = static_cast<uint32_t>(rng() % 5000);
    h.texture_bytes = static_cast<uint32_t>(rng() % 3000);
    h.flags = static_cast<uint32_t>(rng());
    const std::string message = EncodeStreamHeader(h) + std::string(h.geometry_bytes + h.texture_bytes, 'x');
    ASSERT_OK_AND_ASSIGN(const StreamHeader back, DecodeStreamHeader(message));
    EXPECT_EQ(back, h) << "header " << k;
  }
}

TEST(StreamHeaderTest, RejectsMessagesTheHeaderDoesNotDescribe) {
  const StreamHeader h{.frame_id = 3, .geometry_bytes = 10};
  const std::string good = EncodeStreamHeader(h) + std::string(10, 'g');
  ASSERT_TRUE(DecodeStreamHeader(good).ok());
  EXPECT_FALSE(DecodeStreamHeader(good.substr(0, 39)).ok());        // shorter than the header
  EXPECT_FALSE(DecodeStreamHeader(good.substr(0, good.size() - 1)).ok());  // truncated geometry
  EXPECT_FALSE(DecodeStreamHeader(good + "x").ok());                // trailing bytes
  std::string bad_magic = good;
  bad_magic[3] = '2';
  EXPECT_FALSE(DecodeStreamHeader(bad_magic).ok());
  std::string small_header = good;
  small_header[4] = 39;
  EXPECT_FALSE(DecodeStreamHeader(small_header).ok());
  // A later version with a longer header: header_bytes says where the geometry starts.
  std::string longer = good;
  longer[4] = 44;
  longer.insert(40, "\0\0\0\0", 4);
  ASSERT_OK_AND_ASSIGN(const StreamHeader l, DecodeStreamHeader(longer));
  EXPECT_EQ(l.header_bytes, 44u);
  EXPECT_EQ(l.frame_id, 3u);
}

}  // namespace
}  // namespace holocap::server
