#include "capture/simulator/gltf_subject.h"

#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <map>

namespace holocap::capture {
namespace {

// Reads accessor `index` as `count * components` floats (normalised integers mapped to [0, 1],
// plain integers converted). Checks every offset against the buffer.
Status ReadAccessor(const tinygltf::Model& m, int index, int components, const std::string& what,
                    const std::string& file, std::vector<float>* out) {
  if (index < 0 || index >= static_cast<int>(m.accessors.size()))
    return InvalidArgumentError(fmt::format("{}: {}: accessor {} does not exist", file, what, index));
  const tinygltf::Accessor& a = m.accessors[index];
  if (a.sparse.isSparse)
    return InvalidArgumentError(fmt::format("{}: {}: sparse accessors are not supported; re-export without "
                                            "sparse accessors (e.g. gltf-transform copy)", file, what));
  const int got = tinygltf::GetNumComponentsInType(a.type);
  if (got != components)
    return InvalidArgumentError(fmt::format("{}: {}: accessor {} has {} components, expected {}", file, what,
                                            index, got, components));
  if (a.bufferView < 0 || a.bufferView >= static_cast<int>(m.bufferViews.size()))
    return InvalidArgumentError(fmt::format("{}: {}: accessor {} has no valid bufferView", file, what, index));
  const tinygltf::BufferView& view = m.bufferViews[a.bufferView];
  if (view.buffer < 0 || view.buffer >= static_cast<int>(m.buffers.size()))
    return InvalidArgumentError(fmt::format("{}: {}: bufferView {} names a missing buffer", file, what, a.bufferView));
  const std::vector<unsigned char>& data = m.buffers[view.buffer].data;
  const int csize = tinygltf::GetComponentSizeInBytes(a.componentType);
  if (csize <= 0) return InvalidArgumentError(fmt::format("{}: {}: unknown component type {}", file, what, a.componentType));
  const size_t elem = static_cast<size_t>(csize) * components;
  const size_t stride = view.byteStride ? view.byteStride : elem;
  const size_t start = view.byteOffset + a.byteOffset;
  if (a.count > 0 && (start + stride * (a.count - 1) + elem > data.size() ||
                      a.byteOffset + stride * (a.count - 1) + elem > view.byteLength))
    return DataLossError(fmt::format("{}: {}: accessor {} reads past the end of its buffer (truncated .bin?)",
                                     file, what, index));
  out->resize(a.count * components);
  for (size_t i = 0; i < a.count; ++i) {
    const unsigned char* p = data.data() + start + i * stride;
    for (int c = 0; c < components; ++c) {
      const unsigned char* q = p + c * csize;
      float v = 0;
      switch (a.componentType) {
        case TINYGLTF_COMPONENT_TYPE_FLOAT: std::memcpy(&v, q, 4); break;
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE: v = a.normalized ? q[0] / 255.0f : q[0]; break;
        case TINYGLTF_COMPONENT_TYPE_BYTE: {
          const int8_t s = static_cast<int8_t>(q[0]);
          v = a.normalized ? std::max(s / 127.0f, -1.0f) : s;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT: {
          uint16_t s; std::memcpy(&s, q, 2);
          v = a.normalized ? s / 65535.0f : s;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_SHORT: {
          int16_t s; std::memcpy(&s, q, 2);
          v = a.normalized ? std::max(s / 32767.0f, -1.0f) : s;
          break;
        }
        case TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT: {
          uint32_t s; std::memcpy(&s, q, 4);
          v = static_cast<float>(s);
          break;
        }
        default:
          return InvalidArgumentError(fmt::format("{}: {}: unsupported component type {}", file, what, a.componentType));
      }
      (*out)[i * components + c] = v;
    }
  }
  return OkStatus();
}

Status ReadIndices(const tinygltf::Model& m, int index, const std::string& what, const std::string& file,
                   std::vector<uint32_t>* out) {
  if (index < 0 || index >= static_cast<int>(m.accessors.size()))
    return InvalidArgumentError(fmt::format("{}: {}: accessor {} does not exist", file, what, index));
  const tinygltf::Accessor& a = m.accessors[index];
  if (a.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_BYTE &&
      a.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_SHORT && a.componentType != TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT)
    return InvalidArgumentError(fmt::format("{}: {}: indices must be unsigned integers", file, what));
  std::vector<float> f;
  // Unsigned ints above 2^24 lose precision as float: read those directly.
  if (a.componentType == TINYGLTF_COMPONENT_TYPE_UNSIGNED_INT) {
    if (a.sparse.isSparse || a.bufferView < 0 || a.bufferView >= static_cast<int>(m.bufferViews.size()))
      return InvalidArgumentError(fmt::format("{}: {}: index accessor {} has no valid bufferView", file, what, index));
    const tinygltf::BufferView& view = m.bufferViews[a.bufferView];
    if (view.buffer < 0 || view.buffer >= static_cast<int>(m.buffers.size()))
      return InvalidArgumentError(fmt::format("{}: {}: bufferView names a missing buffer", file, what));
    const auto& data = m.buffers[view.buffer].data;
    const size_t stride = view.byteStride ? view.byteStride : 4;
    const size_t start = view.byteOffset + a.byteOffset;
    if (a.count > 0 && start + stride * (a.count - 1) + 4 > data.size())
      return DataLossError(fmt::format("{}: {}: indices read past the end of the buffer", file, what));
    out->resize(a.count);
    for (size_t i = 0; i < a.count; ++i) std::memcpy(&(*out)[i], data.data() + start + i * stride, 4);
    return OkStatus();
  }
  HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, index, 1, what, file, &f));
  out->resize(f.size());
  for (size_t i = 0; i < f.size(); ++i) (*out)[i] = static_cast<uint32_t>(f[i]);
  return OkStatus();
}

Eigen::Matrix4d Trs(const Eigen::Vector3d& t, const Eigen::Quaterniond& r, const Eigen::Vector3d& s) {
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  m.block<3, 3>(0, 0) = r.normalized().toRotationMatrix() * s.asDiagonal();
  m.block<3, 1>(0, 3) = t;
  return m;
}

Status ImageToColor(const tinygltf::Image& img, const std::string& file, ColorImage* out) {
  if (img.image.empty() || img.width <= 0 || img.height <= 0)
    return InvalidArgumentError(fmt::format("{}: image '{}' could not be decoded", file, img.uri));
  if (img.bits != 8)
    return InvalidArgumentError(fmt::format("{}: image '{}' has {} bits per channel; only 8 is supported", file,
                                            img.uri, img.bits));
  const int c = img.component;
  if (c < 1 || c > 4 || img.image.size() < static_cast<size_t>(img.width) * img.height * c)
    return DataLossError(fmt::format("{}: image '{}' has a truncated pixel buffer", file, img.uri));
  *out = ColorImage(img.width, img.height);
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const unsigned char* p = img.image.data() + (static_cast<size_t>(y) * img.width + x) * c;
      out->at(x, y) = c >= 3 ? Rgb8{p[0], p[1], p[2]} : Rgb8{p[0], p[0], p[0]};
    }
  return OkStatus();
}

}  // namespace

Result<std::unique_ptr<GltfSubject>> GltfSubject::Load(const std::filesystem::path& path,
                                                       const std::string& animation) {
  auto subject = std::unique_ptr<GltfSubject>(new GltfSubject());
  HOLOCAP_RETURN_IF_ERROR(subject->LoadModel(path, animation));
  HOLOCAP_RETURN_IF_ERROR(subject->FinishLoading().WithContext(path.string()));
  return subject;
}

Status GltfSubject::LoadModel(const std::filesystem::path& path, const std::string& animation) {
  const std::string file = path.string();
  if (!std::filesystem::exists(path))
    return NotFoundError(fmt::format("{}: glTF file not found; check the path in --subject gltf:PATH", file));
  tinygltf::TinyGLTF loader;
  tinygltf::Model m;
  std::string err, warn;
  std::string ext = path.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), ::tolower);
  const bool ok = ext == ".glb" ? loader.LoadBinaryFromFile(&m, &err, &warn, file)
                                : loader.LoadASCIIFromFile(&m, &err, &warn, file);
  if (!warn.empty()) spdlog::warn("{}: tinygltf: {}", file, warn);
  if (!ok) return InvalidArgumentError(fmt::format("{}: not a readable glTF 2.0 file: {}", file, err));
  name_ = path.stem().string();

  // Nodes and their parents.
  nodes_.resize(m.nodes.size());
  for (size_t i = 0; i < m.nodes.size(); ++i) {
    const tinygltf::Node& n = m.nodes[i];
    NodeRest& r = nodes_[i];
    if (n.matrix.size() == 16) {
      r.has_matrix = true;
      for (int c = 0; c < 4; ++c)
        for (int row = 0; row < 4; ++row) r.matrix(row, c) = n.matrix[c * 4 + row];  // column-major
    }
    if (n.translation.size() == 3) r.translation = {n.translation[0], n.translation[1], n.translation[2]};
    if (n.rotation.size() == 4) r.rotation = Eigen::Quaterniond(n.rotation[3], n.rotation[0], n.rotation[1], n.rotation[2]);
    if (n.scale.size() == 3) r.scale = {n.scale[0], n.scale[1], n.scale[2]};
    for (int child : n.children) {
      if (child < 0 || child >= static_cast<int>(m.nodes.size()) || nodes_[child].parent != -1 || child == int(i))
        return InvalidArgumentError(fmt::format("{}: node {} has an invalid or shared child {}", file, i, child));
      nodes_[child].parent = static_cast<int>(i);
    }
  }
  // Scene roots and a parents-first order.
  const int scene = m.defaultScene >= 0 ? m.defaultScene : 0;
  if (scene >= static_cast<int>(m.scenes.size()))
    return InvalidArgumentError(fmt::format("{}: the file has no scene to render", file));
  std::vector<int> stack(m.scenes[scene].nodes.rbegin(), m.scenes[scene].nodes.rend());
  std::vector<uint8_t> seen(m.nodes.size(), 0);
  while (!stack.empty()) {
    const int n = stack.back();
    stack.pop_back();
    if (n < 0 || n >= static_cast<int>(m.nodes.size()) || seen[n])
      return InvalidArgumentError(fmt::format("{}: scene {} references node {} twice or out of range", file, scene, n));
    seen[n] = 1;
    topo_order_.push_back(n);
    for (auto it = m.nodes[n].children.rbegin(); it != m.nodes[n].children.rend(); ++it) stack.push_back(*it);
  }

  // Skins.
  for (size_t s = 0; s < m.skins.size(); ++s) {
    const tinygltf::Skin& sk = m.skins[s];
    Skin skin;
    skin.joints = sk.joints;
    for (int j : skin.joints)
      if (j < 0 || j >= static_cast<int>(m.nodes.size()))
        return InvalidArgumentError(fmt::format("{}: skin {} names joint node {} that does not exist", file, s, j));
    skin.inverse_bind.assign(skin.joints.size(), Eigen::Matrix4d::Identity());
    if (sk.inverseBindMatrices >= 0) {
      std::vector<float> ibm;
      HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, sk.inverseBindMatrices, 16, fmt::format("skin {} inverseBindMatrices", s), file, &ibm));
      if (ibm.size() != 16 * skin.joints.size())
        return InvalidArgumentError(fmt::format("{}: skin {} has {} inverse bind matrices for {} joints", file, s,
                                                ibm.size() / 16, skin.joints.size()));
      for (size_t j = 0; j < skin.joints.size(); ++j)
        for (int c = 0; c < 4; ++c)
          for (int row = 0; row < 4; ++row) skin.inverse_bind[j](row, c) = ibm[j * 16 + c * 4 + row];
    }
    skins_.push_back(std::move(skin));
  }

  // Geometry: every triangle primitive of every mesh node of the scene, in traversal order.
  int texture_image = -1;
  std::vector<Eigen::Vector2f> uvs;
  bool any_uv = false;
  for (int n : topo_order_) {
    const tinygltf::Node& node = m.nodes[n];
    if (node.mesh < 0) continue;
    if (node.mesh >= static_cast<int>(m.meshes.size()))
      return InvalidArgumentError(fmt::format("{}: node {} names mesh {} that does not exist", file, n, node.mesh));
    if (node.skin >= static_cast<int>(skins_.size()))
      return InvalidArgumentError(fmt::format("{}: node {} names skin {} that does not exist", file, n, node.skin));
    const tinygltf::Mesh& mesh = m.meshes[node.mesh];
    for (size_t pi = 0; pi < mesh.primitives.size(); ++pi) {
      const tinygltf::Primitive& prim = mesh.primitives[pi];
      const std::string what = fmt::format("mesh '{}' primitive {}", mesh.name, pi);
      if (prim.mode != TINYGLTF_MODE_TRIANGLES && prim.mode != -1)
        return InvalidArgumentError(fmt::format("{}: {}: mode {} is not supported (only TRIANGLES)", file, what, prim.mode));
      auto attr = [&](const char* name) {
        auto it = prim.attributes.find(name);
        return it == prim.attributes.end() ? -1 : it->second;
      };
      if (attr("POSITION") < 0) return InvalidArgumentError(fmt::format("{}: {}: no POSITION attribute", file, what));
      std::vector<float> pos;
      HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, attr("POSITION"), 3, what + " POSITION", file, &pos));
      const size_t nv = pos.size() / 3, first = base_positions_.size();
      Part part{n, node.skin, first, nv};
      for (size_t i = 0; i < nv; ++i) base_positions_.emplace_back(pos[3 * i], pos[3 * i + 1], pos[3 * i + 2]);
      // Skinning attributes.
      std::vector<float> jf, wf;
      if (node.skin >= 0) {
        if (attr("JOINTS_0") < 0 || attr("WEIGHTS_0") < 0)
          return InvalidArgumentError(fmt::format("{}: {}: skinned node {} lacks JOINTS_0/WEIGHTS_0", file, what, n));
        HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, attr("JOINTS_0"), 4, what + " JOINTS_0", file, &jf));
        HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, attr("WEIGHTS_0"), 4, what + " WEIGHTS_0", file, &wf));
        if (jf.size() != 4 * nv || wf.size() != 4 * nv)
          return InvalidArgumentError(fmt::format("{}: {}: JOINTS_0/WEIGHTS_0 count differs from POSITION", file, what));
      }
      const int njoints = node.skin >= 0 ? static_cast<int>(skins_[node.skin].joints.size()) : 0;
      for (size_t i = 0; i < nv; ++i) {
        Eigen::Vector4i j = Eigen::Vector4i::Zero();
        Eigen::Vector4f w(1, 0, 0, 0);
        if (node.skin >= 0) {
          for (int k = 0; k < 4; ++k) {
            j[k] = static_cast<int>(jf[4 * i + k]);
            w[k] = wf[4 * i + k];
            if (w[k] != 0 && (j[k] < 0 || j[k] >= njoints))
              return InvalidArgumentError(fmt::format("{}: {}: vertex {} uses joint {} but the skin has {}", file,
                                                      what, i, j[k], njoints));
            if (w[k] == 0) j[k] = 0;
          }
          const float sum = w.sum();
          if (!(sum > 0))
            return InvalidArgumentError(fmt::format("{}: {}: vertex {} has zero skin weights", file, what, i));
          w /= sum;
        }
        joints_.push_back(j);
        weights_.push_back(w);
      }
      // Triangles.
      std::vector<uint32_t> idx;
      if (prim.indices >= 0) {
        HOLOCAP_RETURN_IF_ERROR(ReadIndices(m, prim.indices, what + " indices", file, &idx));
      } else {
        idx.resize(nv);
        for (size_t i = 0; i < nv; ++i) idx[i] = static_cast<uint32_t>(i);
      }
      if (idx.size() % 3 != 0)
        return InvalidArgumentError(fmt::format("{}: {}: {} indices is not a multiple of 3", file, what, idx.size()));
      // Material: base colour factor and texture.
      Rgb8 base{200, 200, 200};
      int tex_image = -1, texcoord = 0;
      double factor[4] = {1, 1, 1, 1};
      if (prim.material >= 0 && prim.material < static_cast<int>(m.materials.size())) {
        const auto& pbr = m.materials[prim.material].pbrMetallicRoughness;
        for (int c = 0; c < 4 && c < static_cast<int>(pbr.baseColorFactor.size()); ++c) factor[c] = pbr.baseColorFactor[c];
        base = {static_cast<uint8_t>(std::clamp(factor[0], 0.0, 1.0) * 255), static_cast<uint8_t>(std::clamp(factor[1], 0.0, 1.0) * 255),
                static_cast<uint8_t>(std::clamp(factor[2], 0.0, 1.0) * 255)};
        const int t = pbr.baseColorTexture.index;
        if (t >= 0 && t < static_cast<int>(m.textures.size()) && m.textures[t].source >= 0 &&
            m.textures[t].source < static_cast<int>(m.images.size())) {
          tex_image = m.textures[t].source;
          texcoord = pbr.baseColorTexture.texCoord;
        }
      }
      const int uv_attr = attr(fmt::format("TEXCOORD_{}", texcoord).c_str());
      bool textured = false;
      std::vector<float> uvf;
      if (tex_image >= 0 && uv_attr >= 0) {
        HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, uv_attr, 2, what + " TEXCOORD", file, &uvf));
        if (uvf.size() != 2 * nv) return InvalidArgumentError(fmt::format("{}: {}: TEXCOORD count differs from POSITION", file, what));
        if (texture_image < 0) {
          texture_image = tex_image;
          HOLOCAP_RETURN_IF_ERROR(ImageToColor(m.images[tex_image], file, &texture_));
          if (factor[0] != 1 || factor[1] != 1 || factor[2] != 1)
            for (Rgb8& p : texture_.pixels())
              p = {static_cast<uint8_t>(std::clamp(p.r * factor[0], 0.0, 255.0)),
                   static_cast<uint8_t>(std::clamp(p.g * factor[1], 0.0, 255.0)),
                   static_cast<uint8_t>(std::clamp(p.b * factor[2], 0.0, 255.0))};
        }
        if (tex_image == texture_image) {
          textured = true;
        } else {
          ColorImage other;
          HOLOCAP_RETURN_IF_ERROR(ImageToColor(m.images[tex_image], file, &other));
          double sum[3] = {0, 0, 0};
          for (const Rgb8& p : other.pixels()) { sum[0] += p.r; sum[1] += p.g; sum[2] += p.b; }
          const double np = std::max<size_t>(1, other.size());
          base = {static_cast<uint8_t>(sum[0] / np), static_cast<uint8_t>(sum[1] / np), static_cast<uint8_t>(sum[2] / np)};
          spdlog::warn("{}: {} uses a second texture; the simulator renders one texture per subject and colours "
                       "this primitive with that texture's mean colour", file, what);
        }
      }
      uvs.resize(base_positions_.size(), Eigen::Vector2f::Zero());
      vertex_colors_.resize(base_positions_.size(), base);
      if (textured) {
        any_uv = true;
        for (size_t i = 0; i < nv; ++i) uvs[first + i] = {uvf[2 * i], uvf[2 * i + 1]};
      }
      for (size_t f = 0; f + 2 < idx.size(); f += 3) {
        if (idx[f] >= nv || idx[f + 1] >= nv || idx[f + 2] >= nv)
          return InvalidArgumentError(fmt::format("{}: {}: index {} out of range ({} vertices)", file, what,
                                                  std::max({idx[f], idx[f + 1], idx[f + 2]}), nv));
        triangles_.emplace_back(first + idx[f], first + idx[f + 1], first + idx[f + 2]);
        triangle_textured_.push_back(textured ? 1 : 0);
      }
      parts_.push_back(part);
    }
  }
  if (base_positions_.empty())
    return InvalidArgumentError(fmt::format("{}: the default scene has no triangle mesh", file));
  num_vertices_ = base_positions_.size();
  if (any_uv) uvs_ = std::move(uvs);

  // Animation.
  for (size_t a = 0; a < m.animations.size(); ++a)
    animation_names_.push_back(m.animations[a].name.empty() ? std::to_string(a) : m.animations[a].name);
  int anim = -1;
  if (animation.empty()) {
    anim = m.animations.empty() ? -1 : 0;
  } else if (animation != "none") {
    for (size_t a = 0; a < m.animations.size(); ++a)
      if (m.animations[a].name == animation) anim = static_cast<int>(a);
    if (anim < 0 && !animation.empty() && std::all_of(animation.begin(), animation.end(), ::isdigit)) {
      const int a = std::stoi(animation);
      if (a < static_cast<int>(m.animations.size())) anim = a;
    }
    if (anim < 0)
      return InvalidArgumentError(fmt::format("{}: no animation '{}'; the file has [{}] (a name or an index), or use 'none'",
                                              file, animation, fmt::join(animation_names_, ", ")));
  }
  if (anim >= 0) {
    name_ += ":" + animation_names_[anim];
    const tinygltf::Animation& an = m.animations[anim];
    for (size_t c = 0; c < an.channels.size(); ++c) {
      const tinygltf::AnimationChannel& ch = an.channels[c];
      const std::string what = fmt::format("animation {} channel {}", anim, c);
      if (ch.target_path == "weights") {
        spdlog::warn("{}: {}: morph-target weights are not simulated; ignoring this channel", file, what);
        continue;
      }
      Channel out;
      out.path = ch.target_path == "translation" ? 0 : ch.target_path == "rotation" ? 1 : ch.target_path == "scale" ? 2 : -1;
      if (out.path < 0) return InvalidArgumentError(fmt::format("{}: {}: unknown target path '{}'", file, what, ch.target_path));
      if (ch.target_node < 0 || ch.target_node >= static_cast<int>(nodes_.size()))
        return InvalidArgumentError(fmt::format("{}: {}: target node {} does not exist", file, what, ch.target_node));
      if (nodes_[ch.target_node].has_matrix)
        return InvalidArgumentError(fmt::format("{}: {}: animates node {} which has a matrix (glTF requires TRS)", file, what, ch.target_node));
      if (ch.sampler < 0 || ch.sampler >= static_cast<int>(an.samplers.size()))
        return InvalidArgumentError(fmt::format("{}: {}: sampler {} does not exist", file, what, ch.sampler));
      const tinygltf::AnimationSampler& s = an.samplers[ch.sampler];
      out.node = ch.target_node;
      out.interpolation = s.interpolation == "STEP" ? 1 : s.interpolation == "CUBICSPLINE" ? 2 : 0;
      if (!s.interpolation.empty() && s.interpolation != "LINEAR" && s.interpolation != "STEP" && s.interpolation != "CUBICSPLINE")
        return InvalidArgumentError(fmt::format("{}: {}: unknown interpolation '{}'", file, what, s.interpolation));
      HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, s.input, 1, what + " input", file, &out.times));
      const int comps = out.path == 1 ? 4 : 3;
      HOLOCAP_RETURN_IF_ERROR(ReadAccessor(m, s.output, comps, what + " output", file, &out.values));
      const size_t per_key = comps * (out.interpolation == 2 ? 3 : 1);
      if (out.times.empty() || out.values.size() != out.times.size() * per_key)
        return InvalidArgumentError(fmt::format("{}: {}: {} key times but {} output values", file, what,
                                                out.times.size(), out.values.size() / comps));
      for (size_t k = 1; k < out.times.size(); ++k)
        if (!(out.times[k] >= out.times[k - 1]))
          return InvalidArgumentError(fmt::format("{}: {}: key times are not increasing at key {}", file, what, k));
      duration_s_ = std::max<double>(duration_s_, out.times.back());
      channels_.push_back(std::move(out));
    }
  }
  return OkStatus();
}

std::vector<Eigen::Matrix4d> GltfSubject::GlobalsFromLocals(const std::vector<Eigen::Matrix4d>& locals) const {
  std::vector<Eigen::Matrix4d> globals(locals.size(), Eigen::Matrix4d::Identity());
  for (int n : topo_order_) {
    const int p = nodes_[n].parent;
    globals[n] = p >= 0 ? Eigen::Matrix4d(globals[p] * locals[n]) : locals[n];
  }
  return globals;
}

std::vector<Eigen::Matrix4d> GltfSubject::NodeGlobalsAt(double t_s) const {
  std::vector<Eigen::Vector3d> trans(nodes_.size()), scale(nodes_.size());
  std::vector<Eigen::Quaterniond> rot(nodes_.size());
  for (size_t n = 0; n < nodes_.size(); ++n) {
    trans[n] = nodes_[n].translation;
    rot[n] = nodes_[n].rotation;
    scale[n] = nodes_[n].scale;
  }
  const double t = duration_s_ > 0 ? std::fmod(std::fmod(t_s, duration_s_) + duration_s_, duration_s_) : 0.0;
  for (const Channel& ch : channels_) {
    const int comps = ch.path == 1 ? 4 : 3;
    const size_t nk = ch.times.size();
    // Key interval [k, k+1] containing t, with clamping outside the keys.
    size_t k = 0;
    double u = 0;
    if (t <= ch.times.front() || nk == 1) {
      k = 0;
    } else if (t >= ch.times.back()) {
      k = nk - 1;
    } else {
      k = static_cast<size_t>(std::upper_bound(ch.times.begin(), ch.times.end(), static_cast<float>(t)) - ch.times.begin()) - 1;
      const double span = ch.times[k + 1] - ch.times[k];
      u = span > 0 ? (t - ch.times[k]) / span : 0.0;
    }
    const size_t k1 = std::min(k + 1, nk - 1);
    Eigen::Vector4d v;
    auto value = [&](size_t key, int which) {  // which: 0 in-tangent, 1 value, 2 out-tangent
      Eigen::Vector4d r = Eigen::Vector4d::Zero();
      const size_t base = ch.interpolation == 2 ? (key * 3 + which) * comps : key * comps;
      for (int c = 0; c < comps; ++c) r[c] = ch.values[base + c];
      return r;
    };
    if (ch.interpolation == 1 || k1 == k || u == 0) {
      v = value(k, 1);
    } else if (ch.interpolation == 2) {
      const double td = ch.times[k1] - ch.times[k];
      const double u2 = u * u, u3 = u2 * u;
      v = (2 * u3 - 3 * u2 + 1) * value(k, 1) + (u3 - 2 * u2 + u) * td * value(k, 2) +
          (-2 * u3 + 3 * u2) * value(k1, 1) + (u3 - u2) * td * value(k1, 0);
    } else if (ch.path == 1) {
      const Eigen::Vector4d a = value(k, 1), b = value(k1, 1);
      const Eigen::Quaterniond qa(a[3], a[0], a[1], a[2]), qb(b[3], b[0], b[1], b[2]);
      const Eigen::Quaterniond q = qa.normalized().slerp(u, qb.normalized());
      v = {q.x(), q.y(), q.z(), q.w()};
    } else {
      v = (1 - u) * value(k, 1) + u * value(k1, 1);
    }
    if (ch.path == 0) trans[ch.node] = v.head<3>();
    if (ch.path == 1) rot[ch.node] = Eigen::Quaterniond(v[3], v[0], v[1], v[2]).normalized();
    if (ch.path == 2) scale[ch.node] = v.head<3>();
  }
  std::vector<Eigen::Matrix4d> locals(nodes_.size());
  for (size_t n = 0; n < nodes_.size(); ++n)
    locals[n] = nodes_[n].has_matrix ? nodes_[n].matrix : Trs(trans[n], rot[n], scale[n]);
  return GlobalsFromLocals(locals);
}

std::vector<Eigen::Matrix4d> GltfSubject::BindPoseNodeGlobals() const {
  std::vector<Eigen::Matrix4d> globals = NodeGlobalsAt(0);
  // Rest pose for non-joints; every joint at the inverse of its inverse bind matrix.
  for (const Skin& s : skins_)
    for (size_t j = 0; j < s.joints.size(); ++j) globals[s.joints[j]] = s.inverse_bind[j].inverse();
  return globals;
}

void GltfSubject::PosedPositions(const std::vector<Eigen::Matrix4d>& globals, std::vector<Eigen::Vector3f>* out) const {
  out->resize(base_positions_.size());
  std::vector<Eigen::Matrix4f> joint_m;
  for (const Part& part : parts_) {
    if (part.skin < 0) {
      const Eigen::Matrix4f g = globals[part.node].cast<float>();
      for (size_t i = part.first; i < part.first + part.count; ++i)
        (*out)[i] = (g * base_positions_[i].homogeneous()).head<3>();
      continue;
    }
    const Skin& s = skins_[part.skin];
    joint_m.resize(s.joints.size());
    for (size_t j = 0; j < s.joints.size(); ++j) joint_m[j] = (globals[s.joints[j]] * s.inverse_bind[j]).cast<float>();
    for (size_t i = part.first; i < part.first + part.count; ++i) {
      const Eigen::Vector4f p = base_positions_[i].homogeneous();
      Eigen::Vector4f acc = Eigen::Vector4f::Zero();
      for (int k = 0; k < 4; ++k)
        if (weights_[i][k] != 0) acc += weights_[i][k] * (joint_m[joints_[i][k]] * p);
      (*out)[i] = acc.head<3>();
    }
  }
}

void GltfSubject::RawPositionsAt(double t_s, std::vector<Eigen::Vector3f>* positions) const {
  PosedPositions(NodeGlobalsAt(t_s), positions);
}

}  // namespace holocap::capture
