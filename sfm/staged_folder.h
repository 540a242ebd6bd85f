// Output folders that replace the one in use only once they are complete.
#pragma once

#include <string>

namespace rgm {

// A folder built at FINAL.partial and swapped in at Commit(): the folder in
// use (FINAL) stays as it was until then, so a failed or killed run loses
// nothing. Commit exchanges the two atomically (renameat2) where the file
// system can, and keeps the replaced folder as FINAL.previous.
class StagedFolder {
 public:
  // Clears a FINAL.partial left by an earlier run and creates it empty.
  explicit StagedFolder(const std::string& final_path);
  StagedFolder(const StagedFolder&) = delete;
  StagedFolder& operator=(const StagedFolder&) = delete;

  const std::string& path() const { return staged_; }
  const std::string& final_path() const { return final_; }
  // FINAL becomes FINAL.previous (replacing an older one); the staged folder
  // becomes FINAL. Throws UserError naming the folders if a rename fails.
  void Commit();

 private:
  std::string final_, staged_;
  bool committed_ = false;
};

}  // namespace rgm
